"""The command line: help, version, errors as one line with exit 2, train -> eval round trip."""

import json
import os
import subprocess
import sys

import pytest

from jaxppo.cli import build_parser, main

SMALL_FLAGS = [
    "--total-steps",
    "2048",
    "--num-envs",
    "4",
    "--num-steps",
    "64",
    "--minibatch-size",
    "64",
    "--num-epochs",
    "1",
    "--hidden-sizes",
    "8,8",
    "--no-progress",
]


def _run(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "jaxppo.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )


def test_help_lists_every_required_flag():
    text = build_parser()._subparsers._group_actions[0].choices["train"].format_help()
    for flag in (
        "--env",
        "--total-steps",
        "--num-envs",
        "--num-steps",
        "--minibatch-size",
        "--num-epochs",
        "--lr",
        "--gamma",
        "--gae-lambda",
        "--clip-eps",
        "--ent-coef",
        "--vf-coef",
        "--max-grad-norm",
        "--preset",
        "--config",
        "--seed",
        "--out",
        "--resume",
    ):
        assert flag in text, flag


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and "jaxppo" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["train", "--no-such-flag", "1"], "unrecognized arguments"),
        (["train", "--num-envs", "abc"], "--num-envs"),
        (["train", "--gamma", "1.5"], "gamma"),
        (["train", "--minibatch-size", "100"], "minibatch_size"),
        (["train", "--preset", "nope"], "preset"),
        (["train", "--env", "CartPole-v1"], "env"),
        (["train", "--lr", "0"], "lr"),
        (["train", "--config", "/no/such/file.toml"], "does not exist"),
        (["eval", "/no/such/run"], "not a run folder"),
        (["train", "--resume", "/no/such/run"], "not a run folder"),
    ],
)
def test_bad_input_is_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_unreadable_config_file(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("num_envs = = 3\n")
    assert main(["train", "--config", str(path)]) == 2
    assert "not readable TOML" in capsys.readouterr().err
    path.write_text("num_envz = 3\n")
    assert main(["train", "--config", str(path)]) == 2
    assert "num_envz" in capsys.readouterr().err


def test_flags_override_file_override_preset(tmp_path, monkeypatch):
    captured = {}

    def fake_train(config, hparams, seed, out_dir, progress):
        captured.update(config=config, hparams=hparams, seed=seed)
        raise SystemExit(0)

    monkeypatch.setattr("jaxppo.runs.trainer.train", fake_train)
    path = tmp_path / "c.toml"
    path.write_text("num_envs = 8\nlr = 0.005\nhidden_sizes = [32, 32]\n")
    with pytest.raises(SystemExit):
        main(
            ["train", "--preset", "article", "--config", str(path), "--lr", "0.002", "--seed", "4"]
        )
    assert captured["config"].num_envs == 8  # file over preset
    assert captured["config"].hidden_sizes == (32, 32)
    assert captured["config"].num_steps == 2048  # preset (article) kept
    assert captured["hparams"].lr == 0.002  # flag over file
    assert captured["seed"] == 4


def test_train_then_eval_subprocess(tmp_path):
    out = tmp_path / "run"
    proc = _run("train", *SMALL_FLAGS, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = proc.stdout.strip().splitlines()[-1]
    assert "steps" in summary and "compile" in summary and "SPS" in summary and "return" in summary
    proc = _run("eval", str(out), "--episodes", "3", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert set(result) == {"mean_return", "std_return", "episodes", "backend", "returns"}
    assert result["episodes"] == 3 and result["backend"] == "jax" and len(result["returns"]) == 3
    proc = _run("eval", str(out), "--episodes", "2", "--backend", "gymnasium", "--stochastic")
    assert proc.returncode == 0 and "gymnasium" in proc.stdout
    # The same folder again without --resume is refused rather than overwritten.
    proc = _run("train", *SMALL_FLAGS, "--out", str(out))
    assert proc.returncode == 2 and "--resume" in proc.stderr


def test_compile_cache_is_written_and_reused(tmp_path):
    env = {**os.environ, "JAXPPO_COMPILE_CACHE": str(tmp_path / "cache")}
    first = _run("train", *SMALL_FLAGS, "--out", str(tmp_path / "a"), env=env)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert entries  # compiled programs were stored
    second = _run("train", *SMALL_FLAGS, "--out", str(tmp_path / "b"), env=env)
    assert second.returncode == 0, second.stderr
    assert sorted(p.name for p in (tmp_path / "cache").iterdir()) == entries  # all hits

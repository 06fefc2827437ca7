"""The command line: help, version, errors as one line with exit 2, train -> eval round trip."""

import json
import os
import subprocess
import sys

import pytest

from jaxppo.cli import build_parser, main
from tests.helpers import SMALL_FLAGS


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
        (["train", "--env", "CartPole-v9"], "env"),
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

    def fake_train(config, hparams, seed, out_dir, progress, num_seeds, processes):
        captured.update(config=config, hparams=hparams, seed=seed, num_seeds=num_seeds)
        raise SystemExit(0)

    monkeypatch.setattr("jaxppo.training.trainer.train", fake_train)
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
    assert set(result) == {"mean_return", "std_return", "episodes", "backend", "returns", "seed"}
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


# --- --env-kwargs ------------------------------------------------------------------------


def _train_args(*argv):
    return build_parser().parse_args(["train", *argv])


def test_env_kwargs_flag_parses_name_value_pairs():
    args = _train_args("--env-kwargs", "max_torque=1.5,g=9.81,max_episode_steps=300")
    assert args.env_kwargs == (("g", 9.81), ("max_episode_steps", 300), ("max_torque", 1.5))
    assert isinstance(args.env_kwargs[1][1], int)
    assert _train_args().env_kwargs is None  # not given: the preset's / file's value stays
    check = build_parser().parse_args(["check", "--env-kwargs", "g=9.81"])
    assert check.env_kwargs == (("g", 9.81),)
    assert build_parser().parse_args(["check"]).env_kwargs == ()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["train", "--env-kwargs", "g"], "--env-kwargs: env_kwargs must be NAME=VALUE pairs"),
        (["train", "--env-kwargs", "g=9.81,=2"], "--env-kwargs"),
        (["check", "--env-kwargs", "g=9.81,torque"], "--env-kwargs"),
        (["train", "--env-kwargs", "gravity=9.81"], "unknown parameter 'gravity'; known"),
        (["train", "--env-kwargs", "g=heavy"], "g must be a finite number"),
        (
            ["train", "--env-backend", "gymnasium", "--env-kwargs", "max_torque=1.5"],
            "cannot express max_torque=1.5",
        ),
    ],
)
def test_bad_env_kwargs_are_one_line_exit_2(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_env_kwargs_flag_overrides_the_file_table(tmp_path, monkeypatch):
    captured = {}

    def fake_train(config, hparams, *args, **kwargs):
        captured.update(config=config)
        raise SystemExit(0)

    monkeypatch.setattr("jaxppo.training.trainer.train", fake_train)
    path = tmp_path / "c.toml"
    path.write_text("num_envs = 8\n\n[env_kwargs]\ng = 9.81\nmax_episode_steps = 300\n")
    with pytest.raises(SystemExit):
        main(["train", "--config", str(path)])
    assert captured["config"].env_kwargs == (("g", 9.81), ("max_episode_steps", 300))
    with pytest.raises(SystemExit):
        main(["train", "--config", str(path), "--env-kwargs", "g=12"])
    assert captured["config"].env_kwargs == (("g", 12),)  # the flag replaces the table


def test_check_refuses_what_gymnasium_cannot_express_before_any_work(tmp_path, capsys):
    out = tmp_path / "check"
    assert main(["check", "--quick", "--env-kwargs", "max_torque=1.5", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        "jaxppo: error: gymnasium's Pendulum-v1 cannot express max_torque=1.5; "
        "compare on jaxppo's env only"
    )
    assert not out.exists()


def test_check_passes_its_env_kwargs_to_the_suite(tmp_path, monkeypatch):
    captured = {}

    def fake_run(mode, out, run_dir=None, env_kwargs=(), env_id="Pendulum-v1"):
        captured.update(mode=mode, env_kwargs=env_kwargs, env_id=env_id)
        return True, "PASS  everything"

    monkeypatch.setattr("jaxppo.check.suite.run", fake_run)
    assert main(["check", "--quick", "--env-kwargs", "g=9.81", "--out", str(tmp_path)]) == 0
    assert captured == {"mode": "quick", "env_kwargs": (("g", 9.81),), "env_id": "Pendulum-v1"}
    argv = ["check", "--quick", "--env", "CartPole-v1", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert captured == {"mode": "quick", "env_kwargs": (), "env_id": "CartPole-v1"}


def test_check_refuses_an_env_without_a_twin_or_preset_in_one_line(tmp_path, capsys):
    argv = ["check", "--quick", "--env", "CartPole-v9", "--out", str(tmp_path / "c")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxppo: error:") and "CartPole-v9" in err and "\n" not in err
    assert not (tmp_path / "c").exists()


def test_config_json_records_env_kwargs_and_eval_uses_them(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["train", *SMALL_FLAGS, "--env-kwargs", "max_torque=1.5,g=9.81", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    assert json.loads((out / "config.json").read_text())["env_kwargs"] == {
        "g": 9.81,
        "max_torque": 1.5,
    }
    from jaxppo.analysis.policy import load_policy

    policy = load_policy(out)
    assert policy.config.env_kwargs == (("g", 9.81), ("max_torque", 1.5))
    assert policy.action_space.high.tolist() == [1.5]
    assert main(["eval", str(out), "--episodes", "2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    # gymnasium has no max_torque: the eval refuses instead of comparing another system.
    assert main(["eval", str(out), "--episodes", "2", "--backend", "gymnasium"]) == 2
    assert "cannot express max_torque=1.5" in capsys.readouterr().err

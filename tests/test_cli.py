"""The command line: help, version, errors as one line with exit 2, train -> eval round trip."""

import json
import re

import pytest

from jaxppo.cli import build_parser, main
from tests.helpers import SMALL_FLAGS, TINY_RUN_FLAGS
from tests.launch import in_process_error, jaxppo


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
        (["train", "--env", "LunarLander-v3"], "did you mean gym:LunarLander-v3?"),
        (["train", "--lr", "0"], "lr"),
        (["train", "--config", "/no/such/file.toml"], "does not exist"),
        (["eval", "/no/such/run"], "not a run folder"),
        (["train", "--resume", "/no/such/run"], "not a run folder"),
        # With --help, what the help's defaults would come from must resolve, not fall back.
        (["train", "--preset", "nope", "--help"], "preset must be one of"),
        (["sweep", "--preset", "nope", "--help"], "preset must be one of"),
        (["train", "--config", "/no/such/file.toml", "--help"], "does not exist"),
        # A field set by a flag and its alias: last-wins would drop one (a swept list).
        (["train", "--lr", "1e-3", "--learning-rate", "3e-3"], "--learning-rate and --lr both"),
        (["sweep", "--learning-rate", "1e-3,3e-3", "--lr", "1e-2"], "--lr and --learning-rate"),
        (["train", "--gym-vector", "async"], "gym_vector='async' is how the gymnasium backend"),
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


@pytest.mark.parametrize(
    "content, needle",
    [
        (bytes(range(256)) * 4, "is not text"),  # a binary file
        (b"a = " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "nests too deep"),
        (b"# " + b"x" * (2**20) + b"\n", "is over 1 MiB"),  # read no further than that
    ],
)
@pytest.mark.parametrize("help_flag", [(), ("--help",)])
def test_a_config_file_that_is_no_config_is_one_line(tmp_path, capsys, content, needle,
                                                     help_flag):  # fmt: skip
    path = tmp_path / "odd.toml"
    path.write_bytes(content)
    assert main(["train", "--config", str(path), *help_flag]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and len(err.splitlines()) == 1, err


def test_flags_override_file_override_preset(tmp_path, monkeypatch):
    captured = {}

    def fake_train(config, hparams, seed, out_dir, progress, num_seeds, processes, **kwargs):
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


def test_train_then_eval(tmp_path, capsys):
    # In this process: the command's own process is smoke-tested in test_classic_control.py.
    # The finished_run fixture's config: its program is compiled once for both.
    out = tmp_path / "run"
    assert main(["train", *TINY_RUN_FLAGS, "--out", str(out)]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    assert "steps" in summary and "compile" in summary and "SPS" in summary and "return" in summary
    assert main(["eval", str(out), "--episodes", "3", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)  # one seed: the multi-seed schema with N = 1
    assert set(result) == {"env", "backend", "stochastic", "episodes", "per_seed", "across_seeds"}
    (only,) = result["per_seed"]
    assert set(only) == {"seed", "mean_return", "std_return", "episodes", "backend", "returns"}
    assert result["episodes"] == 3 and result["backend"] == "jax" and len(only["returns"]) == 3
    assert result["across_seeds"] == {
        "mean": only["mean_return"],
        "iqm": only["mean_return"],
        "ci95": None,
        "seeds": 1,
    }
    argv = ["eval", str(out), "--episodes", "2", "--backend", "gymnasium", "--stochastic"]
    assert main(argv) == 0 and "gymnasium" in capsys.readouterr().out
    # The same folder again without --resume is refused rather than overwritten.
    assert "--resume" in in_process_error(capsys, "train", *TINY_RUN_FLAGS, "--out", out)


@pytest.mark.integration  # a persistent cache is read by a later process
def test_compile_cache_is_written_and_reused(tmp_path):
    env = {"JAXPPO_COMPILE_CACHE": str(tmp_path / "cache")}
    first = jaxppo("train", *SMALL_FLAGS, "--out", tmp_path / "a", env=env)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert entries  # compiled programs were stored
    second = jaxppo("train", *SMALL_FLAGS, "--out", tmp_path / "b", env=env)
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
        # inf in the float32 env; nan cannot be recorded in config.json (any env's kwargs)
        (["train", "--env-kwargs", "g=1e39"], "g must be finite in float32"),
        (["train", "--env-kwargs", "max_torque=-1e39"], "max_torque must be finite in float32"),
        (["train", "--env", "gym:Pendulum-v1", "--env-kwargs", "g=nan"], "g must be finite"),
        (
            ["train", "--env", "gym:CartPole-v1", "--env-kwargs", "max_episode_steps=-1"],
            "max_episode_steps must be a positive integer",
        ),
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

    def fake_run(mode, out, run_dir=None, env_kwargs=(), env_id="Pendulum-v1", say=None, **_):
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


# --- what --help shows, --print-config, aliases ------------------------------------------


def _field_helps(argv):
    """`{dest: help}` of the field flags of `argv`'s subcommand, as --help would show them."""
    sub = build_parser(argv)._subparsers._group_actions[0].choices[argv[0]]
    return {a.dest: a.help for a in sub._actions if a.dest in {"lr", "num_envs", "hidden_sizes"}}


def test_help_shows_each_fields_default_and_the_named_presets(capsys):
    from jaxppo.presets import PRESETS

    fast, cartpole = PRESETS["fast"], PRESETS["cartpole"]
    helps = _field_helps(["train", "--help"])
    assert helps["num_envs"].endswith(f"(default {fast.config.num_envs})")
    assert helps["lr"].endswith(f"(default {fast.hparams.lr!r})")
    assert helps["hidden_sizes"].endswith("(default 64,64)")
    for argv in (["train", "--preset", "cartpole", "--help"], ["train", "--preset=cartpole"]):
        assert _field_helps(argv)["num_envs"].endswith(f"(default {cartpole.config.num_envs})")
    assert _field_helps(["sweep", "--preset", "cartpole", "-h"])["lr"].endswith(
        f"(default {cartpole.hparams.lr!r})"
    )
    # The whole help, as printed: the defaults' source is named once per group.
    with pytest.raises(SystemExit) as e:
        main(["train", "--preset", "acrobot", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps the lines
    assert e.value.code == 0 and "hyperparameters (traced); defaults from preset acrobot" in text
    assert "default Acrobot-v1)" in text and "(default 0.0025)" in text


def test_help_applies_a_config_file_on_the_same_line(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('preset = "cartpole"\nnum_envs = 4\n')
    assert _field_helps(["train", "--config", str(path), "--help"])["num_envs"].endswith(
        "(default 4)"
    )
    # A preset that does not exist: the default preset's values, and the parse reports it;
    # with --help, which would print them instead, it is refused here (the one-line tests).
    assert _field_helps(["train", "--preset", "nope"])["num_envs"].endswith("(default 64)")


def test_print_config_round_trips_through_config(tmp_path, monkeypatch, capsys):
    from jaxppo.presets import resolve

    monkeypatch.chdir(tmp_path)
    given = tmp_path / "given.toml"
    given.write_text(
        "num_envs = 4\nminibatch_size = 64\nent_coef = 0.02\n"
        "\n[env_kwargs]\nmax_episode_steps = 300\n"
    )
    argv = ["--preset", "cartpole", "--config", str(given), "--lr", "0.002", "--gamma", "0.9"]
    assert main(["train", *argv, "--hidden-sizes", "32,16", "--print-config"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("# jaxppo train's resolved config (preset cartpole, then ")
    path = tmp_path / "printed.toml"
    path.write_text(printed)
    flags = {"lr": 0.002, "gamma": 0.9, "hidden_sizes": (32, 16)}
    assert resolve(None, path, {}) == resolve("cartpole", given, flags)
    config, hparams = resolve(None, path, {})
    assert config.num_envs == 4 and config.env == "CartPole-v1" and hparams.ent_coef == 0.02
    assert dict(config.env_kwargs) == {"max_episode_steps": 300}
    from jaxppo.presets import starting_preset

    assert starting_preset(None, path) == "cartpole"  # runs from the file keep its name
    # Printed again from the printed file: the same fields.
    assert main(["train", "--config", str(path), "--print-config"]) == 0
    again = capsys.readouterr().out
    assert again.split("\n", 2)[2] == printed.split("\n", 2)[2]
    assert not (tmp_path / "runs").exists()  # nothing trained


def test_print_config_validates_like_a_run(capsys):
    assert main(["train", "--minibatch-size", "100", "--print-config"]) == 2
    err = capsys.readouterr().err
    assert "minibatch_size" in err and len(err.strip().splitlines()) == 1


def test_other_libraries_flag_names_are_aliases():
    args = _train_args(
        "--learning-rate", "1e-3", "--total-timesteps", "5000", "--update-epochs", "3",
        "--clip-coef", "0.1",
    )  # fmt: skip
    assert (args.lr, args.total_steps, args.num_epochs, args.clip_eps) == (1e-3, 5000, 3, 0.1)
    args = _train_args("--n-epochs", "7", "--clip-range", "0.3")
    assert (args.num_epochs, args.clip_eps) == (7, 0.3)
    sweep = build_parser().parse_args(["sweep", "--learning-rate", "1e-4,3e-4", "--n-epochs", "2"])
    assert sweep.lr == "1e-4,3e-4" and sweep.num_epochs == "2"


def test_a_run_without_out_is_named_by_env_preset_and_seed(tmp_path, monkeypatch):
    import re

    captured = []

    def fake_train(config, hparams, *args, out_dir, **kwargs):
        captured.append(out_dir)
        raise SystemExit(0)

    monkeypatch.setattr("jaxppo.training.trainer.train", fake_train)
    path = tmp_path / "c.toml"
    path.write_text('preset = "acrobot"\n')
    for argv in (
        ["--preset", "cartpole", "--seed", "5", "--lr", "0.002"],  # flags keep the preset's name
        ["--config", str(path), "--num-seeds", "3"],  # the file's preset
        ["--env", "MountainCar-v0"],  # the default preset
    ):
        with pytest.raises(SystemExit):
            main(["train", *argv])
    stamp = r"__\d{8}-\d{6}-\d{6}"
    names = [str(p) for p in captured]
    assert re.fullmatch(r"runs/CartPole-v1__cartpole__5" + stamp, names[0]), names[0]
    assert re.fullmatch(r"runs/Acrobot-v1__acrobot__0-2" + stamp, names[1]), names[1]
    assert re.fullmatch(r"runs/MountainCar-v0__fast__0" + stamp, names[2]), names[2]
    with pytest.raises(SystemExit):
        main(["train", "--out", str(tmp_path / "mine")])
    assert captured[-1] == tmp_path / "mine"  # --out is kept


def test_check_help_says_what_the_code_does(tmp_path, monkeypatch):
    check = build_parser()._subparsers._group_actions[0].choices["check"]
    helps = {a.dest + a.option_strings[0]: a.help for a in check._actions if a.option_strings}
    assert "100k learning steps" in helps["mode--quick"]
    for text in helps.values():  # timings belong to benchmarks/results, not to --help
        assert not re.search(r"\bminutes?\b|\bseconds?\b|\bcores\b", text or ""), text
    assert helps["mode--full"].startswith("the default") and "article" in helps["mode--full"]
    modes = []

    def fake_run(mode, out, run_dir=None, env_kwargs=(), env_id="Pendulum-v1", say=None, **_):
        modes.append(mode)
        return True, "PASS  everything"

    monkeypatch.setattr("jaxppo.check.suite.run", fake_run)
    assert main(["check", "--out", str(tmp_path)]) == 0
    assert main(["check", "--full", "--out", str(tmp_path)]) == 0
    assert modes == ["full", "full"]  # no flag is --full


def test_print_config_of_a_run_folder(tmp_path, capsys):
    from jaxppo.presets import PRESETS, resolve
    from jaxppo.store.run_folder import RunFolder
    from jaxppo.store.spec import RunSpec

    preset = PRESETS["acrobot"]
    folder = RunFolder(tmp_path / "run")
    with folder.lock():
        folder.create(RunSpec(preset.config, preset.hparams, seed=2, num_seeds=1))
    assert main(["train", "--resume", str(folder.path), "--print-config"]) == 0
    printed = capsys.readouterr().out
    assert f"(the run {folder.path})" in printed.splitlines()[0]
    path = tmp_path / "again.toml"
    path.write_text(printed)
    assert resolve(None, path, {}) == (preset.config.resolved(), preset.hparams)


def test_an_env_gymnasium_cannot_draw_is_refused_before_any_install_advice(
    finished_run, tmp_path, monkeypatch, capsys
):
    """A gymnax run without pygame said "install .[render]" first, and only once that was
    done that gymnax envs are not drawn: the refusal that holds whatever is installed comes
    first."""
    import shutil

    pytest.importorskip("gymnax", reason="a gymnax run needs the gymnax extra")
    run = shutil.copytree(finished_run, tmp_path / "run")
    config = json.loads((run / "config.json").read_text())
    config["env"] = "gymnax:Catch-bsuite"
    (run / "config.json").write_text(json.dumps(config))

    def no_pygame():
        from jaxppo.errors import ConfigError

        raise ConfigError("rendering needs pygame")

    from jaxppo.reference import render

    monkeypatch.setattr(render, "check_dependencies", no_pygame)
    assert main(["eval", str(run), "--render", str(tmp_path / "e.gif")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no twin of gymnax:Catch-bsuite" in err, err
    assert not (tmp_path / "e.gif").exists()

"""Any gymnasium env through the gymnasium backend: `--env gym:<id>` (`envs.gymnasium_env`).

The envs are the test's own (`tests/envs/toy_gym.py`, registered on import as a user's
package would), gymnasium's CartPole and, with the box2d extra, LunarLander-v3.
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxppo import envs
from jaxppo.config import Config, HyperParams
from jaxppo.envs.spaces import Box, Discrete, MultiDiscrete
from jaxppo.errors import ConfigError
from tests.launch import in_process, jaxppo, one_line_error

ROOT = Path(__file__).resolve().parents[2]
CORRIDOR = "gym:tests.envs.toy_gym:jaxppo-test/Corridor-v0"
DRIFT = "gym:tests.envs.toy_gym:jaxppo-test/Drift-v0"


def _jaxppo(*args, timeout=600):
    # From the repository root: where `tests.envs.toy_gym` imports from, as a user's package.
    return jaxppo(*args, timeout=timeout, cwd=ROOT)


def _one_line(proc) -> str:
    return one_line_error(proc, 2)


def test_a_gym_env_carries_gymnasium_s_spaces_limit_and_threshold():
    cartpole = envs.make("gym:CartPole-v1")
    assert cartpole.id == "gym:CartPole-v1" and cartpole.action_space == Discrete(2)
    assert cartpole.observation_space.shape == (4,)
    assert cartpole.default_params.max_episode_steps == 500
    assert cartpole.solved_return[0] == 475.0
    pendulum = envs.make("gym:Pendulum-v1", g=9.81, max_episode_steps=50)
    assert isinstance(pendulum.action_space, Box) and pendulum.action_space.shape == (1,)
    assert pendulum.default_params.max_episode_steps == 50
    corridor = envs.make(CORRIDOR)  # a Dict observation, flattened: 7 one-hot cells + steps
    assert corridor.observation_space.shape == (8,) and corridor.action_space == Discrete(2)
    drift = envs.make("gym:tests.envs.toy_gym:Drift", max_episode_steps=30)  # a class
    assert drift.default_params.max_episode_steps == 30 and drift.action_space.shape == (1,)
    assert envs.make("gym:tests.envs.toy_gym:Drift").default_params.max_episode_steps is None
    assert envs.make("gym:CartPole-v1") == cartpole and hash(cartpole) == hash(
        envs.make("gym:CartPole-v1")
    )


def test_a_gym_env_has_no_jittable_step_and_trains_on_gymnasium_s_backend():
    env = envs.make("gym:CartPole-v1")
    with pytest.raises(ValueError, match="stepped by gymnasium in Python"):
        env.reset(None, env.default_params)
    assert Config(env="gym:CartPole-v1").resolved().env_backend == "gymnasium"
    assert Config(env="CartPole-v1").resolved().env_backend == "jax"
    assert not envs.is_jittable("gym:CartPole-v1") and envs.is_jittable("CartPole-v1")


@pytest.mark.parametrize(
    "source, env_id, said",
    [
        ('raise RuntimeError("import boom")\n', "gym:{m}:Env", "raised RuntimeError: import boom"),
        ("def broken(:\n", "gym:{m}:Env", "raised SyntaxError: invalid syntax"),
        (None, "gym:.{m}:Env", "is not an absolute module name"),
        (None, "gym::Env", "is not an absolute module name"),
    ],
)
def test_an_env_module_that_fails_to_import_is_one_line(tmp_path, monkeypatch, source, env_id,
                                                        said):  # fmt: skip
    module = f"jaxppo_test_module_{abs(hash((source, env_id))) % 10**8}"
    if source is not None:
        (tmp_path / f"{module}.py").write_text(source)
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError, match=said):
        Config(env=env_id.format(m=module)).validate()


def test_render_mode_is_not_an_env_parameter():
    with pytest.raises(ConfigError, match="render_mode is not an env parameter"):
        Config(env="gym:CartPole-v1", env_kwargs={"render_mode": "human"}).validate()


def test_bad_gym_ids_and_kwargs_are_one_line():
    with pytest.raises(ConfigError, match="^gym:NoSuchEnv-v0: gymnasium cannot make it: "):
        Config(env="gym:NoSuchEnv-v0").validate()
    with pytest.raises(ConfigError, match="^gym:CartPole-v1: gymnasium cannot make it: .*bogus"):
        Config(env="gym:CartPole-v1", env_kwargs="bogus=1").validate()
    with pytest.raises(ConfigError, match="^gym:no_such_module:X-v0: cannot import"):
        Config(env="gym:no_such_module:X-v0").validate()
    with pytest.raises(ValueError, match="MultiDiscrete and MultiBinary action spaces; got Tuple"):
        envs.make("gym:tests.envs.toy_gym:TwoButtons")  # a Tuple action


def test_train_eval_render_and_plot_a_registered_gym_env(tmp_path, capsys):
    def _jaxppo(*args):  # in this process (tests.envs.toy_gym imports from here)
        return in_process(capsys, *args)

    run = tmp_path / "corridor"
    flags = ["--env", CORRIDOR, "--total-steps", "4096", "--num-envs", "4", "--num-steps", "64"]
    flags += ["--minibatch-size", "64", "--num-epochs", "4", "--lr", "3e-3"]
    proc = _jaxppo("train", "--preset", "cartpole", *flags, "--no-progress", "--out", run)
    assert proc.returncode == 0, proc.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["env"] == CORRIDOR and config["env_backend"] == "gymnasium"
    assert (run / "curve.png").is_file()
    proc = _jaxppo("eval", run, "--episodes", "10", "--json")  # gymnasium's, by default
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["backend"] == "gymnasium" and len(report["per_seed"][0]["returns"]) == 10
    # Walking right from the middle takes 3-4 steps: +1 less 0.01 a step. A policy that has
    # not learned wanders and is cut at 40 steps (-0.4).
    assert report["per_seed"][0]["mean_return"] > 0.9, report
    line = _one_line(_jaxppo("eval", run, "--backend", "jax"))
    assert "stepped by gymnasium in Python" in line and "--backend gymnasium" in line
    if importlib.util.find_spec("pygame") is not None:  # the render extra draws the frames
        proc = _jaxppo("eval", run, "--render", tmp_path / "corridor.gif", "--json")
        assert proc.returncode == 0, proc.stderr
        assert (tmp_path / "corridor.gif").read_bytes()[:3] == b"GIF"
        assert json.loads(proc.stdout)["frames"] in (2, 3, 4)  # straight to the right end
    proc = _jaxppo("plot", run, "--out", tmp_path / "curve.png")
    assert proc.returncode == 0, proc.stderr
    from jaxppo.analysis.policy import load_policy

    sys.path.insert(0, str(ROOT))
    policy = load_policy(run)
    obs = np.zeros(8, np.float32)
    obs[3] = 1.0  # in the middle cell
    assert int(policy(obs)) == 1  # walks right


@pytest.mark.integration  # async: one gymnasium process per env
def test_an_entry_point_trains_async_and_what_cannot_be_is_refused(tmp_path):
    run = tmp_path / "drift"
    flags = ["--total-steps", "2048", "--num-envs", "2", "--num-steps", "64"]
    flags += ["--minibatch-size", "64", "--num-epochs", "2", "--no-progress"]
    proc = _jaxppo(
        "train",
        "--env-entry-point",
        "tests.envs.toy_gym:Drift",
        "--env-kwargs",
        "max_episode_steps=32,push=0.2",
        "--gym-vector",
        "async",
        *flags,
        "--out",
        run,
    )
    assert proc.returncode == 0, proc.stderr
    config = json.loads((run / "config.json").read_text())
    assert config["env"] == "gym:tests.envs.toy_gym:Drift" and config["gym_vector"] == "async"
    # A later command reads the module from the folder: not installed, so trusted by name.
    line = _one_line(_jaxppo("eval", run, "--episodes", "3"))
    assert "'tests.envs.toy_gym' is not an installed package" in line, line
    proc = _jaxppo("eval", run, "--episodes", "3", "--json", "--trust-env-module")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["per_seed"][0]["episodes"] == 3
    line = _one_line(_jaxppo("train", "--env", DRIFT, "--env-backend", "jax", *flags))
    assert "trains on the gymnasium backend only" in line
    line = _one_line(_jaxppo("train", "--env", "gym:NoSuchEnv-v0", *flags))
    assert line.startswith("jaxppo: error: gym:NoSuchEnv-v0: gymnasium cannot make it")
    line = _one_line(_jaxppo("check", "--env", "gym:CartPole-v1", "--out", tmp_path / "c"))
    assert "no twin of gym:CartPole-v1" in line and "jaxppo's twins" in line
    # Without a time limit an evaluation might never end: refused before it starts.
    bare = tmp_path / "bare"
    entry = ["--env-entry-point", "tests.envs.toy_gym:Drift", *flags, "--out", bare]
    assert _jaxppo("train", *entry).returncode == 0
    line = _one_line(_jaxppo("eval", bare, "--trust-env-module"))
    assert "has no time limit" in line


def test_the_gymnasium_backend_bootstraps_at_a_gym_env_s_time_limit():
    """Corridor truncates at 40 steps and terminates at its end: the rollout's flags are
    gymnasium's, so the learner bootstraps only where a time limit cut in."""
    import jax

    from jaxppo.ppo.update import make_components
    from jaxppo.training.gymnasium_rollout import GymnasiumRollout

    config = Config(env=CORRIDOR, num_envs=3, num_steps=100, minibatch_size=50).validate()
    parts = make_components(config)
    params = parts.network.init(jax.random.key(0))
    gym = GymnasiumRollout(config.env, 3, parts.network, seed=0)
    try:
        _, traj = gym.collect(jax.random.key(1), gym.initial_carry(), params, None, 100)
    finally:
        gym.close()
    terminated, truncated = np.asarray(traj.terminated), np.asarray(traj.truncated)
    assert truncated.any() and not (terminated & truncated).any()
    rewards = np.asarray(traj.reward)
    assert np.all(rewards[terminated] == 1.0) and np.all(rewards[truncated] == -0.01)
    assert traj.obs.shape == (100, 3, 8)


def test_lunar_lander_trains_and_evaluates(tmp_path):
    pytest.importorskip("Box2D", reason="needs gymnasium[box2d] (the box2d extra)")
    run = tmp_path / "lunar"
    flags = ["--env", "gym:LunarLander-v3", "--total-steps", "4096", "--num-envs", "4"]
    flags += ["--num-steps", "128", "--minibatch-size", "128", "--num-epochs", "2"]
    proc = _jaxppo("train", *flags, "--no-progress", "--out", run)
    assert proc.returncode == 0, proc.stderr
    proc = _jaxppo("eval", run, "--episodes", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["env"] == "gym:LunarLander-v3"


def test_a_gym_env_trains_from_python(tmp_path):
    from jaxppo.training.trainer import train

    config = Config(
        env="gym:CartPole-v1", total_steps=1024, num_envs=2, num_steps=256, minibatch_size=128
    ).validate()
    result = train(config, HyperParams(), out_dir=tmp_path / "r", progress=False)
    assert result.metrics["episode_return"].shape == (1, 2)  # two updates of 512 steps


def test_an_entry_point_must_be_an_env_class(tmp_path):
    """A received run folder names its entry point: nothing but a gymnasium.Env class is
    built from it (`os:system` would be called with the folder's env_kwargs)."""
    with pytest.raises(ConfigError, match=r"os\.system is not a gymnasium\.Env class"):
        Config(env="gym:os:system", env_kwargs="command=true").validate()
    from jaxppo.store.spec import RunSpec

    run = tmp_path / "received"
    run.mkdir()
    marker = tmp_path / "ran"
    spec = RunSpec(Config(env="gym:CartPole-v1"), HyperParams(), 0, 1).to_json()
    (run / "config.json").write_text(json.dumps(spec))  # a folder as jaxppo writes one
    assert _jaxppo("plot", run, "--out", tmp_path / "p.png").stderr.count("no metrics") == 1
    spec.update(env="gym:os:system", env_kwargs={"command": f"touch {marker}"})
    (run / "config.json").write_text(json.dumps(spec))  # ... then rewritten by someone
    for command in (("eval", run), ("plot", run, "--out", tmp_path / "p.png")):
        line = _one_line(_jaxppo(*command))
        assert "os.system is not a gymnasium.Env class" in line
        assert not marker.exists()


def test_what_the_gymnasium_backend_cannot_train_is_refused_before_any_folder(tmp_path, capsys):
    from tests.launch import in_process_error

    small = ["--total-steps", "4096", "--no-progress"]
    run = tmp_path / "seeds"
    line = in_process_error(capsys, "train", "--env", "gym:CartPole-v1", "--num-seeds", "2",
                            *small, "--out", run)  # fmt: skip
    assert "one agent at a time" in line and "2 seed(s)" in line, line
    assert not run.exists()
    sweep = tmp_path / "sweep"
    line = in_process_error(capsys, "sweep", "--env", "gym:CartPole-v1", "--lr", "1e-3,3e-3",
                            *small, "--out", sweep)  # fmt: skip
    assert "one agent at a time" in line and "2 combination(s)" in line, line
    assert not sweep.exists()


def test_a_folder_holding_a_gymnasium_backend_run_gives_advice_that_works(tmp_path, capsys):
    from jaxppo.store.run_folder import RunFolder
    from jaxppo.store.spec import RunSpec
    from tests.launch import in_process_error

    run = RunFolder(tmp_path / "run")
    spec = RunSpec(Config(env="gym:CartPole-v1", total_steps=4096), HyperParams(), 0, 1, ())
    with run.lock():
        run.create(spec.validate())  # as a run stopped before its first update leaves it
    line = in_process_error(capsys, "train", "--env", "gym:CartPole-v1", "--total-steps",
                            "4096", "--out", run.path)  # fmt: skip
    assert "already holds a run" in line and "cannot be resumed" in line, line
    assert "--resume" not in line, line  # a resume of it is refused
    line = in_process_error(capsys, "train", "--resume", run.path)
    assert "resume needs env_backend='jax'" in line, line


_MISBEHAVING = "gym:tests.envs.toy_gym:Misbehaving"


@pytest.mark.integration
@pytest.mark.parametrize(
    "fault, vector, said",
    [
        ("step", "sync", "its step raised RuntimeError: the step broke"),
        ("reset", "sync", "its reset raised ValueError: no reset today"),
        ("shape", "sync", "its step raised ValueError"),
        ("text", "sync", "could not convert string to float: 'hello'"),
        ("step", "async", "its step raised RuntimeError: the step broke"),  # in a worker
        ("exit", "async", "its step raised EOFError (a worker process of its vector env ended)"),
    ],
)
def test_an_env_that_raises_or_returns_garbage_is_one_line(tmp_path, fault, vector, said):
    run = tmp_path / "run"
    flags = ["--env", _MISBEHAVING, "--env-kwargs", f"fault={fault}", "--total-steps", "256",
             "--num-envs", "2", "--num-steps", "64", "--minibatch-size", "64", "--no-progress",
             "--gym-vector", vector, "--out", run]  # fmt: skip
    # gymnasium's own env checker warns of the bad observations first (its lines, not ours).
    quiet = {"PYTHONWARNINGS": "ignore"}
    line = one_line_error(jaxppo("train", *flags, env=quiet, cwd=ROOT), 1)
    assert line.startswith(f"jaxppo: error: {_MISBEHAVING}: ") and said in line, line
    assert f"{run} holds the run's settings only" in line, line  # what the folder holds
    # The folder that is left says, in one line, that it cannot be resumed.
    line = one_line_error(jaxppo("train", *flags, env=quiet, cwd=ROOT), 2)
    assert "already holds a run (a gymnasium-backend run, which cannot be resumed)" in line


@pytest.mark.integration
@pytest.mark.parametrize("fault", ["render", "resize"])
def test_an_env_that_renders_no_frame_is_one_line(tmp_path, fault):
    pytest.importorskip("pygame", reason="rendering needs pygame (pip install -e '.[render]')")
    run = tmp_path / "run"
    flags = ["--env", _MISBEHAVING, "--env-kwargs", f"fault={fault},max_episode_steps=20",
             "--total-steps", "128", "--num-envs", "2", "--num-steps", "64", "--minibatch-size",
             "64", "--no-progress", "--out", run]  # fmt: skip
    done = jaxppo("train", *flags, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    gif = tmp_path / "episode.gif"
    quiet = {"PYTHONWARNINGS": "ignore"}  # gymnasium's env checker warns first (its line)
    eval_render = ("eval", run, "--render", gif, "--trust-env-module")
    line = one_line_error(jaxppo(*eval_render, env=quiet, cwd=ROOT), 1)
    said = {"render": "its render returned None", "resize": "its render returned a frame of"}
    assert f"{_MISBEHAVING}: {said[fault]}" in line, line
    assert not gif.exists()


SWITCHES = "gym:tests.envs.toy_gym:jaxppo-test/Switches-v0"
DOORS = "gym:tests.envs.toy_gym:jaxppo-test/Doors-v0"
_SMALL = ["--total-steps", "8192", "--num-envs", "8", "--num-steps", "64",
          "--minibatch-size", "128", "--num-epochs", "4", "--lr", "3e-3",
          "--hidden-sizes", "32", "--no-progress"]  # fmt: skip


def test_multi_discrete_and_multi_binary_actions_take_gymnasiums_spaces():
    space = envs.make(SWITCHES).action_space
    assert space == MultiDiscrete((3, 2)) and space.dtype == np.int64
    binary = envs.make(SWITCHES, binary=True).action_space
    assert binary == MultiDiscrete((2, 2, 2), dtype=np.int8)
    assert not envs.make(SWITCHES).has_action_mask and envs.make(DOORS).has_action_mask


@pytest.mark.parametrize("binary", [False, True], ids=["MultiDiscrete", "MultiBinary"])
def test_a_factored_action_env_trains_end_to_end_and_evaluates_in_gymnasium(
    tmp_path, capsys, binary
):
    run = tmp_path / "switches"
    kwargs = ["--env-kwargs", "binary=true"] if binary else []
    proc = in_process(capsys, "train", "--env", SWITCHES, *kwargs, *_SMALL, "--out", run)
    assert proc.returncode == 0, proc.stderr
    proc = in_process(capsys, "eval", run, "--episodes", "20", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)["per_seed"][0]
    # 10 steps, one point per dimension matched: 20 (30 for three switches) when learned;
    # a policy that had not learned matches at random (about 8, or 15).
    best = 30.0 if binary else 20.0
    assert report["mean_return"] > 0.9 * best, report
    sys.path.insert(0, str(ROOT))
    from jaxppo.analysis.policy import load_policy

    action = load_policy(run)(np.eye(6 if binary else 5, dtype=np.float32)[0])
    assert action.dtype == (np.int8 if binary else np.int64) and action.shape == (len(action),)


@pytest.mark.parametrize(
    "fault, said",
    [
        ("short", "gave one of shape (3,)"),
        ("none", "gave none"),
        ("text", "gave one of shape (1,)"),
    ],
)
def test_a_gym_envs_broken_mask_is_one_line_naming_the_env(tmp_path, fault, said, capsys):
    # The reset's mask is sound, the steps' are not (words become one flag per env): the
    # rollout checks each call's before a step is taken with it.
    run = tmp_path / fault
    flags = ["--env", DOORS, "--env-kwargs", f"fault={fault}", *_SMALL, "--out", run]
    line = one_line_error(in_process(capsys, "train", *flags), 1)
    assert "jaxppo-test/Doors-v0: its step" in line and said in line, line
    assert "as info['action_mask']; its action space takes masks of shape (4,)" in line, line


def test_a_gym_envs_action_mask_is_obeyed_in_training_and_evaluation(tmp_path, capsys):
    # Doors raises on an illegal action: training and evaluation finishing is the check.
    run = tmp_path / "doors"
    proc = in_process(capsys, "train", "--env", DOORS, *_SMALL, "--out", run)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((run / "config.json").read_text())["action_mask"] == "auto"
    proc = in_process(capsys, "eval", run, "--episodes", "20", "--json")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)["per_seed"][0]
    assert report["illegal_actions"] == 0 and report["steps"] == 200, report
    assert report["mean_return"] > 9.0, report  # an open door, not the always-open 0-pay one
    # With the mask off, the policy soon opens a locked door, and gymnasium's error is a line.
    off = tmp_path / "off"
    proc = in_process(
        capsys, "train", "--env", DOORS, *_SMALL, "--action-mask", "off", "--out", off
    )
    line = one_line_error(proc, 1)
    assert "its step raised RuntimeError: door" in line and "is locked" in line, line

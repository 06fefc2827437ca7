"""Bad input as a user types it, each in a real `jaxppo` process: exit 2, one line on stderr
naming the field, file or env, no traceback, and nothing written. The same refusals are
tested in process (where they live); these are the command line's own word for them."""

import pytest

from tests.launch import ROOT, jaxppo, one_line_error

pytestmark = pytest.mark.integration

_CASES = [
    (["--env-kwargs", "g=1e39"], "g must be finite in float32"),
    (["--env", "gym:Pendulum-v1", "--env-kwargs", "g=nan"], "g must be finite"),
    (["--env", "gym:CartPole-v1", "--env-kwargs", "max_episode_steps=-1"], "max_episode_steps"),
    (["--env", "gym:CartPole-v1", "--env-kwargs", "render_mode=human"], "render_mode"),
    (["--env", "gym:CartPole-v1", "--num-seeds", "2"], "one agent at a time"),
    (["--env", "gym:.evil:Env"], "is not an absolute module name"),
    (["--env", "LunarLander-v3"], "did you mean gym:LunarLander-v3?"),
    (["--gym-vector", "async"], "gym_vector='async'"),
    (["--lr", "1e-3", "--learning-rate", "3e-3"], "--learning-rate and --lr both set lr"),
    (["--preset", "nope", "--help"], "preset must be one of"),
    (["--env", "gym:Taxi-v3"], "Please use `Taxi-v4` instead"),  # not gymnasium's warning too
    (["--memory", "gru", "--env-backend", "gymnasium"], "memory='gru' needs env_backend jax"),
    (["--torso", "cnn"], "torso: cnn reads grid observations"),
    (["--memory", "rnn"], "memory must be one of none, gru, lstm"),
    (["--action-mask", "on"], "action_mask must be one of"),
]


@pytest.mark.parametrize("flags, said", _CASES, ids=[" ".join(f) for f, _ in _CASES])
def test_bad_train_input_is_one_line_and_writes_nothing(tmp_path, flags, said):
    run = tmp_path / "run"
    line = one_line_error(jaxppo("train", *flags, "--out", run, cwd=tmp_path), 2)
    assert said in line, line
    assert not run.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "content, said",
    [(bytes(range(256)) * 4, "is not text"), (b"a = " + b"[" * 100_000, "nests too deep")],
)
def test_a_config_file_that_is_no_config_is_one_line(tmp_path, content, said):
    path = tmp_path / "odd.toml"
    path.write_bytes(content)
    line = one_line_error(jaxppo("train", "--config", path, "--out", tmp_path / "run"), 2)
    assert said in line, line
    assert not (tmp_path / "run").exists()


def test_a_sweep_the_gymnasium_backend_cannot_train_is_refused_before_its_folder(tmp_path):
    sweep = tmp_path / "sweep"
    flags = ["--env", "gym:CartPole-v1", "--lr", "1e-3,3e-3", "--out", sweep]
    line = one_line_error(jaxppo("sweep", *flags, cwd=ROOT), 2)
    assert "one agent at a time" in line, line
    assert not sweep.exists()

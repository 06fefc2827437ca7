"""The host driver: outputs, checkpoints (round trip, atomicity, corruption), resume, NaN stop."""

import csv
import dataclasses
import json

import jax
import numpy as np
import pytest

from jaxppo.analysis.policy import load_policy, load_run
from jaxppo.config import HyperParams
from jaxppo.errors import ConfigError, TrainingDiverged
from jaxppo.store import checkpoint
from jaxppo.store.checkpoint import state_template
from jaxppo.store.spec import RunSpec
from jaxppo.training.program import chunk_length
from jaxppo.training.trainer import train
from tests.helpers import SMALL


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    return train(SMALL, HyperParams(), seed=3, out_dir=out, progress=False)


def test_chunk_length_covers_any_count_in_about_25_chunks():
    for n in [1, 7, 20, 97, 244, 487, 488, 10**9]:
        length = chunk_length(n)
        chunks = -(-n // length)
        assert 1 <= length and chunks <= 25 and (length == 1 or chunks >= 13)


def test_run_folder_contents(finished_run):
    run_dir = finished_run.run_dir
    for name in ("config.json", "metrics.csv", "curve.png", "checkpoint.msgpack", "summary.json"):
        assert (run_dir / name).is_file(), name
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["num_envs"] == 8 and saved["seed"] == 3 and saved["lr"] == 3e-4
    with (run_dir / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == SMALL.num_updates
    assert [int(r["update"]) for r in rows] == list(range(1, 21))
    assert {r["seed"] for r in rows} == {"3"}
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["seeds"] == [3] and summary["env_steps"] == SMALL.num_updates * 256
    for column in (
        "update",
        "env_steps",
        "wall_s",
        "episode_return",
        "policy_loss",
        "value_loss",
        "entropy",
        "approx_kl",
        "clip_frac",
        "explained_variance",
        "learning_rate",
    ):
        assert column in rows[0]
    assert (run_dir / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "steady" in finished_run.summary() and "compile" in finished_run.summary()


def test_checkpoint_round_trip(finished_run):
    run = load_run(finished_run.run_dir)
    assert run.config == SMALL.resolved() and run.update == SMALL.num_updates
    state = run.state
    np.testing.assert_array_equal(state.params, finished_run.state.params)
    np.testing.assert_array_equal(
        jax.random.key_data(state.key), jax.random.key_data(finished_run.state.key)
    )
    assert state.update_step.tolist() == [SMALL.num_updates]
    for a, b in zip(
        jax.tree_util.tree_leaves(state.opt_state),
        jax.tree_util.tree_leaves(finished_run.state.opt_state),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def test_load_policy_numpy_in_numpy_out(finished_run):
    policy = load_policy(finished_run.run_dir)
    single = policy(np.zeros(3, np.float32))
    batch = policy(np.zeros((5, 3), np.float32))
    assert single.shape == (1,) and batch.shape == (5, 1)
    assert isinstance(single, np.ndarray) and single.dtype == np.float32
    assert np.all(np.abs(batch) <= 2.0)
    np.testing.assert_array_equal(batch[0], single)  # deterministic
    with pytest.raises(ValueError, match="shape"):
        policy(np.zeros(4))


def test_resume_equals_uninterrupted_run(tmp_path, finished_run):
    out = tmp_path / "resumed"
    partial = train(SMALL, HyperParams(), seed=3, out_dir=out, progress=False, stop_after=8)
    assert int(partial.state.update_step[0]) < SMALL.num_updates
    resumed = train(None, out_dir=out, resume=True, progress=False)
    assert int(resumed.state.update_step[0]) == SMALL.num_updates
    np.testing.assert_array_equal(resumed.state.params, finished_run.state.params)
    for a, b in zip(
        jax.tree_util.tree_leaves(resumed.state.env),
        jax.tree_util.tree_leaves(finished_run.state.env),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    with (out / "metrics.csv").open() as f:
        assert [int(r["update"]) for r in csv.DictReader(f)] == list(range(1, 21))


def test_leftover_temp_file_is_ignored(tmp_path, finished_run):
    run = load_run(finished_run.run_dir)
    flat = run.spec.to_json()
    path = tmp_path / "atomic" / "checkpoint.msgpack"
    path.parent.mkdir()
    checkpoint.save(path, run.state, flat, run.update)
    (path.parent / ".checkpoint.msgpack.abc123.tmp").write_bytes(b"half a checkpoint")
    restored, payload = checkpoint.load(path, run.state, flat)
    np.testing.assert_array_equal(restored.params, run.state.params)
    assert payload["update"] == run.update
    assert [p.name for p in path.parent.iterdir()].count("checkpoint.msgpack") == 1


def test_corrupt_missing_and_mismatched_checkpoints(tmp_path, finished_run):
    run = load_run(finished_run.run_dir)
    flat, state = run.spec.to_json(), run.state
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load(tmp_path / "nothing", state, flat)
    bad = tmp_path / "corrupt.msgpack"
    good_bytes = (finished_run.run_dir / "checkpoint.msgpack").read_bytes()
    bad.write_bytes(good_bytes[: len(good_bytes) // 2])
    with pytest.raises(checkpoint.CheckpointError, match="corrupt"):
        checkpoint.load(bad, state, flat)
    bad.write_bytes(b"\x00garbage" * 10)
    with pytest.raises(checkpoint.CheckpointError, match="not a jaxppo"):
        checkpoint.load(bad, state, flat)
    flipped = bytearray(good_bytes)
    flipped[-5] ^= 1
    bad.write_bytes(bytes(flipped))
    with pytest.raises(checkpoint.CheckpointError, match="checksum"):
        checkpoint.load(bad, state, flat)
    path = finished_run.run_dir / "checkpoint.msgpack"
    with pytest.raises(checkpoint.CheckpointError, match="num_envs"):
        checkpoint.load(path, state, {**flat, "num_envs": 16})
    other = state_template(
        RunSpec(dataclasses.replace(SMALL, hidden_sizes=(8,)), HyperParams(), seed=3)
    )
    with pytest.raises(checkpoint.CheckpointError, match="does not match"):
        checkpoint.load(path, other)


def test_an_older_runs_checkpoint_loads_without_the_fields_added_since(tmp_path, finished_run):
    """A checkpoint written before a config field existed (`gym_vector`) saved a config
    without it: it is the same run, read as its config.json is read."""
    run = load_run(finished_run.run_dir)
    flat = run.spec.to_json()
    older = {k: v for k, v in flat.items() if k != "gym_vector"}
    path = tmp_path / "checkpoint.msgpack"
    checkpoint.save(path, run.state, older, run.update)
    restored, _ = checkpoint.load(path, run.state, flat)
    np.testing.assert_array_equal(restored.params, run.state.params)
    checkpoint.save(path, run.state, {**older, "num_envs": 16}, run.update)
    with pytest.raises(checkpoint.CheckpointError, match="fields differ: num_envs"):
        checkpoint.load(path, run.state, flat)


def test_nan_stops_training_and_keeps_last_good_checkpoint(tmp_path):
    # An absurd learning rate drives the parameters to inf/NaN within a few updates.
    config = dataclasses.replace(SMALL, total_steps=100 * 256)
    with pytest.raises(TrainingDiverged, match=r"at update \d+") as info:
        train(
            config,
            HyperParams(lr=1e30, max_grad_norm=1e30),
            out_dir=tmp_path / "nan",
            progress=False,
        )
    assert "last good checkpoint" in str(info.value)
    assert np.all(np.isfinite(np.asarray(load_run(tmp_path / "nan").state.params)))


def test_invalid_config_is_rejected_before_compiling(tmp_path):
    with pytest.raises(ConfigError, match="minibatch_size"):
        train(dataclasses.replace(SMALL, minibatch_size=100), out_dir=tmp_path / "x")
    with pytest.raises(ConfigError, match="gamma"):
        train(SMALL, HyperParams(gamma=2.0), out_dir=tmp_path / "y")
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_the_python_entry_takes_a_preset_or_an_env_id_as_the_command_line_does():
    import jaxppo
    from jaxppo.errors import ConfigError
    from jaxppo.presets import DEFAULT_PRESET, PRESETS
    from jaxppo.training.trainer import config_of_name

    assert config_of_name("cartpole") == (PRESETS["cartpole"].config, PRESETS["cartpole"].hparams)
    config, hparams = config_of_name("CartPole-v1")  # `jaxppo train --env CartPole-v1`
    default = PRESETS[DEFAULT_PRESET]
    assert config == dataclasses.replace(default.config, env="CartPole-v1")
    assert hparams == default.hparams
    with pytest.raises(ConfigError, match="did you mean gym:LunarLander-v3"):
        jaxppo.train("LunarLander-v3")
    with pytest.raises(ConfigError, match="a Config, a preset's name or an env id, got int"):
        jaxppo.train(3)


@pytest.mark.parametrize("memory", ["gru", "lstm"])
def test_a_recurrent_run_resumes_to_the_uninterrupted_run_and_its_policy_remembers(
    tmp_path, memory
):
    from jaxppo.analysis.evaluate import evaluate_jax, evaluate_run
    from jaxppo.ppo.update import make_components

    config = dataclasses.replace(SMALL, env="CartPole-v1", memory=memory, minibatch_size=64,
                                 total_steps=12 * 256)  # fmt: skip
    whole = train(config, HyperParams(), seed=1, out_dir=tmp_path / "whole", progress=False)
    out = tmp_path / "resumed"
    train(config, HyperParams(), seed=1, out_dir=out, progress=False, stop_after=5)
    resumed = train(None, out_dir=out, resume=True, progress=False)
    assert resumed.state.env.memory is not None and resumed.state.env.memory.any()
    ours, theirs = (
        checkpoint.to_host(jax.tree_util.tree_leaves(r.state)) for r in (resumed, whole)
    )
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)  # the checkpoint held the recurrent state
    # The loaded policy carries its state from call to call, and forgets it on reset().
    policy = load_policy(out)
    obs = np.array([0.01, 0.0, 0.02, 0.0], np.float32)
    first = [int(policy(obs)) for _ in range(3)]
    assert policy.memory is not None and policy.memory.shape == (policy.memory_size,)
    policy.reset()
    assert policy.memory is None and [int(policy(obs)) for _ in range(3)] == first
    # The gymnasium evaluator carries the state through each episode as a loop by hand does.
    import gymnasium

    report = evaluate_run(load_run(out), 4, seed=0, backend="gymnasium")
    env, by_hand = gymnasium.make("CartPole-v1"), []
    for i in range(4):
        (obs, _), total, done = env.reset(seed=i), 0.0, False
        policy.reset()
        while not done:
            obs, reward, terminated, truncated, _ = env.step(int(policy(obs)))
            total, done = total + reward, terminated or truncated
        by_hand.append(total)
    np.testing.assert_array_equal(report.results[0].returns, by_hand)
    # So does the jax evaluator, fused into one scan or stepped from Python.
    fused = evaluate_run(load_run(out), 4, seed=0).results[0].returns
    parts = make_components(config)
    host = evaluate_jax(policy.act_fn, policy.params, policy.obs_stats, parts.env, 4, 0,
                        host_loop=True, memory_size=policy.memory_size).returns  # fmt: skip
    np.testing.assert_array_equal(fused, host)

"""The classic-control benchmark rows at tiny sizes: env-only loops and the CartPole peers'
command lines (parsed only: the peers' venvs are not this one, and no peer runs here)."""

import importlib.util
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.harness import env_only, peers, suite
from jaxppo.presets import PRESETS

PEERS_DIR = Path(__file__).resolve().parents[2] / "benchmarks" / "peers"


def _script(name: str):
    """A peer script as a module (its heavy imports are inside `main`); its folder goes on
    `sys.path` as when it runs, for the module the SB3-family scripts share."""
    if str(PEERS_DIR) not in sys.path:
        sys.path.insert(0, str(PEERS_DIR))
    spec = importlib.util.spec_from_file_location(f"peer_{name}", PEERS_DIR / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("env_id", envs.registered_ids())
def test_env_only_loop_runs_for_every_registered_env(env_id):
    assert env_only.jaxppo_steps_per_second(2, 4, repeats=1, env_id=env_id) > 0
    assert env_only.gymnasium_steps_per_second(2, 2, env_id=env_id) > 0
    gymnax = env_only.gymnax_steps_per_second(2, 4, repeats=1, env_id=env_id)
    assert gymnax is None or gymnax > 0
    (row,) = env_only.env_only_rows((2,), 4, 2, (env_id,))
    assert row["env"] == env_id and row["num_envs"] == 2
    assert row["jaxppo_sps"] > 0 and row["gymnasium_sps"] > 0
    assert row["gymnasium_mode"] in ("vector_entry_point", "sync")
    assert (row["gymnax_sps"] is None) == (row["vs_gymnax"] is None)
    if row["gymnax_sps"] is None:
        assert row["gymnax_note"]


def test_env_ids_cover_the_registry_pendulum_first():
    ids = env_only.env_ids()
    assert ids[0] == "Pendulum-v1" and sorted(ids) == sorted(envs.registered_ids())
    assert env_only.gymnasium_vector_mode("CartPole-v1") == "vector_entry_point"


@pytest.mark.parametrize("env_id", envs.registered_ids())
def test_random_actions_lie_in_the_action_space(env_id):
    space = envs.make(env_id).action_space
    actions = np.asarray(env_only.action_sampler(space, 64)(jax.random.key(1)))
    assert actions.shape == (64, *space.shape)
    assert all(space.contains(a) for a in actions)


def test_rejax_script_takes_the_cartpole_preset_as_flags():
    preset = PRESETS["cartpole"]
    config, hparams = preset.config, preset.hparams
    flags = peers.rejax_flags(config, hparams)
    args = _script("rejax_ppo").parse_args([*flags, "--total-steps", "4096", "--eval"])
    assert args.env == "CartPole-v1" and args.eval
    assert (args.num_envs, args.num_steps) == (config.num_envs, config.num_steps)
    assert (args.minibatch_size, args.num_epochs) == (config.minibatch_size, config.num_epochs)
    assert args.hidden_sizes == config.hidden_sizes and args.activation == config.activation
    assert args.anneal_lr == config.anneal_lr and args.normalize_obs == config.normalize_obs
    for name in ("lr", "gamma", "gae_lambda", "clip_eps", "ent_coef", "vf_coef", "max_grad_norm"):
        assert getattr(args, name) == pytest.approx(float(getattr(hparams, name))), name


def test_rejax_script_keeps_its_pendulum_defaults():
    args = _script("rejax_ppo").parse_args([])
    assert args.env == "Pendulum-v1" and not args.anneal_lr and not args.eval
    assert (args.num_envs, args.num_steps, args.minibatch_size) == (1, 2048, 64)
    assert (args.num_epochs, args.lr, args.ent_coef) == (10, 3e-4, 0.01)
    with pytest.raises(SystemExit):
        _script("rejax_ppo").parse_args(["--env", "CartPole-v1", "--minibatch-size", "3"])


@pytest.mark.parametrize("name", ["sb3_ppo", "sbx_ppo"])
def test_sb3_and_sbx_scripts_take_env_cartpole_with_rl_zoo_hyperparams(name):
    script = _script(name)
    args = script.parse_args(["--env", "CartPole-v1", "--total-steps", "4096", "--eval"])
    assert args.env == "CartPole-v1" and args.eval and args.total_steps == 4096
    assert (args.num_envs, args.num_steps) == (8, 32)  # rl-zoo's n_envs, n_steps
    zoo = script.hyperparams("CartPole-v1")
    assert (zoo["batch_size"], zoo["n_epochs"], zoo["gamma"], zoo["gae_lambda"]) == (
        256,
        20,
        0.98,
        0.8,
    )
    assert zoo["ent_coef"] == 0.0
    # lin_1e-3 and lin_0.2: linear in SB3's progress remaining (1 at the start, 0 at the end)
    assert zoo["learning_rate"](1.0) == pytest.approx(1e-3)
    assert zoo["learning_rate"](0.25) == pytest.approx(2.5e-4)
    assert zoo["clip_range"](0.5) == pytest.approx(0.1)
    default = script.parse_args([])
    assert (default.env, default.num_envs, default.num_steps) == ("Pendulum-v1", 1, 2048)


def test_cartpole_peer_runs_parse_with_their_scripts():
    runs = peers.cartpole_peer_runs(200_000, PRESETS["cartpole"])
    assert [r.name for r in runs] == ["rejax", "sb3", "sbx"]
    for run in runs:
        args = _script(Path(run.script).stem).parse_args(list(run.args))
        assert args.env == "CartPole-v1" and args.total_steps == 200_000 and args.eval


def test_missing_cartpole_peer_venv_names_the_env(tmp_path):
    (tmp_path / "setup.sh").write_text("")
    (run,) = [r for r in peers.cartpole_peer_runs(4096, PRESETS["cartpole"]) if r.name == "sb3"]
    row = peers.run_peer(tmp_path, run)
    assert "no venv" in row["error"] and row["env"] == "CartPole-v1"


def test_plans_size_the_cartpole_rows():
    preset = PRESETS["cartpole"].config
    quick = suite.PLANS["quick"]
    assert quick.cartpole_steps >= preset.batch_size
    assert not quick.run_peers
    full = suite.PLANS["full"]
    assert full.cartpole_steps is None and full.run_peers  # None: the preset's total steps

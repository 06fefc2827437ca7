"""The actor-critic's torsos: an MLP over a vector, a convolution first over a grid."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxppo.config import Config
from jaxppo.errors import ConfigError
from jaxppo.ppo import networks
from jaxppo.ppo.memory import estimate_training, num_params
from jaxppo.ppo.update import make_components
from tests import probes

TINY = Config(total_steps=256, num_envs=4, num_steps=64, minibatch_size=64, hidden_sizes=(8,))


@pytest.fixture(autouse=True)
def _probes_registered(monkeypatch):
    probes.registered(monkeypatch)


@pytest.mark.parametrize("jit", [False, True])
def test_the_patch_convolution_is_a_valid_convolution(jit):
    grid = (6, 5, 3)
    x = jax.random.normal(jax.random.key(0), (2, 7, int(np.prod(grid))))
    kernel = jax.random.normal(jax.random.key(1), (networks.CONV_KERNEL,) * 2 + (3, 4))
    patches = (jax.jit(networks._patches, static_argnums=1) if jit else networks._patches)(x, grid)
    ours = patches @ kernel.reshape(-1, 4)  # the dense layer's kernel, (i, j, c) major to minor
    theirs = jax.lax.conv_general_dilated(
        x.reshape(-1, *grid), kernel, (1, 1), "VALID", dimension_numbers=("NHWC", "HWIO", "NHWC")
    ).reshape(2, 7, 4, 3, 4)
    np.testing.assert_allclose(ours, theirs, rtol=1e-5, atol=1e-5)
    assert ours.shape[-3:] == (4, 3, 4)
    assert networks.conv_output_size(grid) == 4 * 3 * networks.CONV_FEATURES


def _param_names(config: Config) -> set[str]:
    network = make_components(config).network
    shapes = jax.eval_shape(network.module.init, jax.random.key(0), jnp.zeros((1, network.obs_dim)))
    return set(shapes["params"]["torso"])


def test_auto_reads_a_grid_env_with_a_cnn_and_a_vector_env_with_an_mlp():
    grid_env = dataclasses.replace(TINY, env=probes.GridReward.id)
    assert "conv" in _param_names(grid_env)  # torso auto
    assert "conv" not in _param_names(dataclasses.replace(grid_env, torso="mlp"))
    assert "conv" not in _param_names(TINY)  # Pendulum: a vector
    with pytest.raises(ConfigError, match="^torso: cnn reads grid observations; Pendulum-v1"):
        make_components(dataclasses.replace(TINY, torso="cnn"))


@pytest.mark.parametrize("torso", ["mlp", "cnn"])
def test_the_memory_estimate_counts_the_convolution(torso):
    config = dataclasses.replace(TINY, env=probes.GridReward.id, torso=torso)
    parts = make_components(config)
    grid = parts.network.module.grid
    counted = num_params(16, parts.network.distribution, (8,), True, grid)
    assert counted == parts.network.init(jax.random.key(0)).size
    mlp = estimate_training(dataclasses.replace(config, torso="mlp"))
    if torso == "cnn":
        assert estimate_training(config).activations > mlp.activations

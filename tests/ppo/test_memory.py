"""Memory estimates size the network's head from the env's action distribution."""

import dataclasses

import jax
import pytest

from jaxppo.config import Config
from jaxppo.errors import ConfigError
from jaxppo.ppo.memory import check_training_fits, estimate_training, num_params
from jaxppo.ppo.update import make_components


@pytest.mark.parametrize(
    "env_id", ["Pendulum-v1", "CartPole-v1", "Acrobot-v1", "MountainCarContinuous-v0"]
)
@pytest.mark.parametrize("shared", [True, False])
def test_parameter_count_is_the_networks(env_id, shared):
    config = Config(env=env_id, hidden_sizes=(7, 5), shared_backbone=shared)
    network = make_components(config).network
    counted = num_params(network.obs_dim, network.distribution, (7, 5), shared)
    assert counted == network.init(jax.random.key(0)).size


def test_a_discrete_head_is_sized_by_its_actions():
    # CartPole's head has two logits and no log-std; Pendulum's one mean and one log-std.
    cartpole = estimate_training(Config(env="CartPole-v1", hidden_sizes=(64, 64)))
    acrobot = estimate_training(Config(env="Acrobot-v1", hidden_sizes=(64, 64)))
    assert acrobot.params > cartpole.params  # 6 inputs and 3 logits against 4 and 2


def test_an_absurd_discrete_run_is_refused_in_one_line():
    config = dataclasses.replace(
        Config(env="CartPole-v1"), num_envs=10**7, num_steps=1000, minibatch_size=10**7
    )
    with pytest.raises(ConfigError, match="GiB") as info:
        check_training_fits(config)
    assert "\n" not in str(info.value)


def test_a_refusal_of_many_seeds_names_a_part_that_matters():
    # Parts are per seed and the total covers every seed: the refusal gives the biggest
    # part's share of the total, never "mostly activations: 0.0 GiB".
    config = Config(hidden_sizes=(64, 64))
    with pytest.raises(ConfigError) as info:
        check_training_fits(config, num_seeds=10**7)
    message = str(info.value)
    assert "0.0 GiB" not in message and "% of it" in message, message

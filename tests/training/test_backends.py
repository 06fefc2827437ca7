"""Each `env_backend` value is one `Backend`, the only place the driver learns what it can do."""

import dataclasses

import pytest

from jaxppo.config import BACKEND_TRAITS, CONFIG_FIELDS, HyperParams
from jaxppo.errors import ConfigError
from jaxppo.store.run_folder import RunFolder
from jaxppo.store.spec import RunSpec
from jaxppo.training import backends
from tests.helpers import TINY


def test_every_value_config_admits_has_its_backend():
    choices = CONFIG_FIELDS["env_backend"].metadata["choices"]
    assert set(choices) == {"auto", *backends.BACKENDS}  # auto: the one a run resolves it to
    choices = tuple(backends.BACKENDS)
    assert all(backends.BACKENDS[name].name == name for name in choices)
    assert set(BACKEND_TRAITS) == set(choices)  # and what the layers below need of each


def test_make_train_refuses_a_backend_whose_host_holds_the_envs():
    from jaxppo.ppo.update import make_train

    with pytest.raises(ConfigError, match="make_train steps its envs inside the program"):
        make_train(dataclasses.replace(TINY, env_backend="gymnasium"))


def test_the_gymnasium_backend_refuses_a_resume_and_many_agents(tmp_path):
    gym = dataclasses.replace(TINY, env_backend="gymnasium")
    one = RunSpec(gym, HyperParams(), 0, 1, ()).validate()
    backends.check_backend(one, resume=False)
    with pytest.raises(ConfigError, match="resume needs env_backend='jax'"):
        backends.check_backend(one, resume=True)
    with pytest.raises(ConfigError, match="trains one agent at a time"):
        backends.check_backend(RunSpec(gym, HyperParams(), 0, 2, ()).validate(), resume=False)
    jax_run = RunSpec(TINY, HyperParams(), 0, 2, ()).validate()
    backends.check_backend(jax_run, resume=True)
    folder = RunFolder(tmp_path / "run")
    assert (
        backends.resume_hint(jax_run, folder) == f"resume with: jaxppo train --resume {folder.path}"
    )
    assert backends.resume_hint(one, folder) == "gymnasium-backend runs cannot be resumed"

"""`Config.env_kwargs`: the environment's parameters, as gymnasium.make takes them."""

import dataclasses
import json

import pytest

from jaxppo.config import Config, HyperParams, apply_overrides, from_dict, to_dict
from jaxppo.config_files import load_toml
from jaxppo.envs.kwargs import parse_env_kwargs
from jaxppo.errors import ConfigError
from jaxppo.ppo.update import make_components
from jaxppo.presets import PRESETS


def test_default_is_no_kwargs():
    assert Config().env_kwargs == ()
    assert to_dict(Config(), HyperParams())["env_kwargs"] == {}


@pytest.mark.parametrize(
    "value",
    [
        {"max_torque": 1.5, "g": 9.81},
        (("max_torque", 1.5), ("g", 9.81)),
        [["g", 9.81], ["max_torque", 1.5]],
        "max_torque=1.5,g=9.81",
    ],
)
def test_mappings_pairs_and_text_become_sorted_hashable_pairs(value):
    config = Config(env_kwargs=value).validate()
    assert config.env_kwargs == (("g", 9.81), ("max_torque", 1.5))
    assert hash(config) == hash(Config(env_kwargs={"g": 9.81, "max_torque": 1.5}))
    assert dataclasses.replace(Config(), env_kwargs=value) == config


def test_json_round_trip():
    config = dataclasses.replace(
        PRESETS["fast"].config, env_kwargs={"g": 9.81, "max_episode_steps": 300}
    )
    data = to_dict(config, PRESETS["fast"].hparams)
    assert data["env_kwargs"] == {"g": 9.81, "max_episode_steps": 300}  # a JSON object
    text = json.dumps(data)
    back, hparams = from_dict(json.loads(text))
    assert back == config and hash(back) == hash(config)
    assert back.env_kwargs == (("g", 9.81), ("max_episode_steps", 300))


def test_toml_table(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text("num_envs = 8\n\n[env_kwargs]\ng = 9.81\nmax_episode_steps = 300\n")
    config, _ = apply_overrides(Config(), HyperParams(), load_toml(path))
    assert config.validate().env_kwargs == (("g", 9.81), ("max_episode_steps", 300))
    assert config.num_envs == 8
    path.write_text('env_kwargs = "g=9.81"\n')  # NAME=VALUE text works too
    config, _ = apply_overrides(Config(), HyperParams(), load_toml(path))
    assert config.env_kwargs == (("g", 9.81),)


def test_parse_env_kwargs_types():
    assert parse_env_kwargs("g=9.81, max_episode_steps=300,") == (
        ("g", 9.81),
        ("max_episode_steps", 300),
    )
    assert parse_env_kwargs("a=1,b=2.5,c=true,d=False,e=text") == (
        ("a", 1),
        ("b", 2.5),
        ("c", True),
        ("d", False),
        ("e", "text"),
    )
    assert parse_env_kwargs("") == ()
    assert isinstance(parse_env_kwargs("m=2")[0][1], int)


@pytest.mark.parametrize("text", ["g", "g=", "=9.81", "g=9.81,max_torque", "9g=1"])
def test_parse_env_kwargs_rejects_malformed_pairs(text):
    with pytest.raises(ConfigError, match="env_kwargs must be NAME=VALUE pairs") as e:
        parse_env_kwargs(text)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "value, needle",
    [
        ({"gravity": 9.81}, "unknown parameter 'gravity'; known parameters: dt, g, l, m, "),
        ({"g": "heavy"}, "g must be a finite number"),
        ({"max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
        ((("g", 9.0), ("g", 9.81)), "names a parameter twice"),
        ((1, 2), "env_kwargs must be NAME=VALUE pairs"),
    ],
)
def test_validate_rejects_bad_kwargs_in_one_line(value, needle):
    with pytest.raises(ConfigError, match="env_kwargs") as e:
        Config(env_kwargs=value).validate()
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_from_dict_rejects_unknown_names():
    data = to_dict(Config(), HyperParams())
    data["env_kwargs"] = {"gg": 1.0}
    with pytest.raises(ConfigError, match="env_kwargs: .*unknown parameter 'gg'; known"):
        from_dict(data)


def test_gymnasium_backend_refuses_what_gymnasium_cannot_express(tmp_path):
    from jaxppo.training.trainer import train

    Config(env_backend="gymnasium", env_kwargs={"g": 9.81, "max_episode_steps": 50}).validate()
    config = Config(env_backend="gymnasium", env_kwargs={"max_torque": 1.5}).validate()
    with pytest.raises(ConfigError, match="cannot express max_torque=1.5"):
        train(config, out_dir=tmp_path / "run")  # refused before anything is written
    assert not (tmp_path / "run").exists()
    Config(env_kwargs={"max_torque": 1.5}).validate()  # jaxppo's env can


def test_make_components_builds_the_env_with_the_kwargs():
    config = Config(env_kwargs={"g": 9.81, "max_torque": 1.5})
    parts = make_components(config)
    assert parts.env_params.g == 9.81 and parts.env_params.max_torque == 1.5
    assert parts.env.action_space.high.tolist() == [1.5]
    assert make_components(Config()).env_params.g == 10.0


def test_a_config_file_may_name_its_preset(tmp_path):
    from jaxppo.presets import PRESETS, resolve

    path = tmp_path / "run.toml"
    path.write_text('preset = "cartpole"\nnum_envs = 4\nlr = 1e-3\n')
    config, hparams = resolve(None, path, {})
    assert config.env == "CartPole-v1" and config.num_envs == 4  # the file over its preset
    assert hparams.lr == pytest.approx(1e-3)
    assert config.num_steps == PRESETS["cartpole"].config.num_steps
    # Flags over the file, and --preset over the file's preset.
    config, _ = resolve("acrobot", path, {"num_envs": 8})
    assert config.env == "Acrobot-v1" and config.num_envs == 8
    path.write_text("preset = 3\n")
    with pytest.raises(ConfigError, match="preset must be a name"):
        resolve(None, path, {})
    path.write_text('preset = "nope"\n')
    with pytest.raises(ConfigError, match="preset must be one of"):
        resolve(None, path, {})


def test_the_readme_config_file_example_resolves(tmp_path):
    from pathlib import Path

    from jaxppo.presets import resolve

    readme = (Path(__file__).parents[1] / "README.md").read_text()
    example = readme.split("```toml\n", 1)[1].split("```", 1)[0]
    path = tmp_path / "run.toml"
    path.write_text(example)
    config, hparams = resolve(None, path, {})
    config.validate()
    hparams.validate()
    assert config.env == "CartPole-v1" and config.num_envs == 16
    assert dict(config.env_kwargs) == {"max_episode_steps": 300}


def test_config_replace_is_validated_like_the_rest():
    config = Config().replace(num_envs=4, hidden_sizes=[32, 32])
    assert config.num_envs == 4 and config.hidden_sizes == (32, 32)  # a list becomes a tuple
    assert hash(config) == hash(Config(num_envs=4, hidden_sizes=(32, 32)))
    with pytest.raises(ConfigError, match="minibatch_size must divide"):
        Config().replace(minibatch_size=100)
    with pytest.raises(ConfigError, match="unknown Config field 'lr'; known fields: env"):
        Config().replace(lr=1e-3)  # a hyperparameter: HyperParams.replace


def test_preset_of_names_a_preset_only_when_exact():
    from jaxppo.presets import preset_of

    cartpole = PRESETS["cartpole"]
    assert preset_of(cartpole.config, cartpole.hparams) == "cartpole"
    assert preset_of(cartpole.config, cartpole.hparams.replace(lr=0.5)) is None
    assert (
        preset_of(cartpole.config.replace(num_envs=4, minibatch_size=128), cartpole.hparams) is None
    )
    assert preset_of(Config(), HyperParams()) == "article"


def test_a_config_is_a_value_and_resolving_it_is_one_explicit_step(monkeypatch):
    from jaxppo import envs

    built = []
    real_make = envs.make
    monkeypatch.setattr(envs, "make", lambda *a, **k: built.append(a) or real_make(*a, **k))
    gym = Config(env="gym:CartPole-v1")
    brax = Config(env="brax:fast", env_kwargs={"x": 1.0})  # never built: no extra needed
    assert built == [] and gym.env_backend == "auto" and brax.env_kwargs == (("x", 1.0),)
    assert gym == Config(env="gym:CartPole-v1") and hash(gym) == hash(Config(env=gym.env))
    resolved = gym.resolved()
    assert resolved.env_backend == "gymnasium" and resolved.resolved() is resolved
    assert Config().resolved() == Config(env_backend="jax") and built == []
    Config(env="CartPole-v1").validate()
    assert built == [("CartPole-v1",)]  # validating builds the env once, to check its kwargs
    with pytest.raises(ConfigError, match="env_backend: gym:CartPole-v1 is stepped by gymnasium"):
        Config(env="gym:CartPole-v1", env_backend="jax").validate()


def test_a_run_records_the_backend_it_trains_on_never_auto():
    from jaxppo.store.spec import RunSpec

    spec = RunSpec(Config(env="CartPole-v1"), HyperParams())
    assert spec.config.env_backend == "jax" and spec.to_json()["env_backend"] == "jax"
    assert RunSpec(Config(env="gym:CartPole-v1"), HyperParams()).config.env_backend == "gymnasium"

"""Compiles are reused in one process: a second `train` whose static config equals an
earlier one's (only traced hyperparameters or the seed differ) compiles nothing, and one
whose static config differs gets a program of its own."""

import dataclasses

import jax
import numpy as np
import pytest

from jaxppo import envs
from jaxppo.config import HyperParams
from jaxppo.training import gymnasium_program, jax_program
from jaxppo.training.program import KeptPrograms
from jaxppo.training.trainer import train
from tests.helpers import TINY, env_params

COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@pytest.fixture
def count_compiles(fresh_compiles):
    """A list that gets one entry per XLA compile while the test runs."""
    compiles = []

    def listener(event, duration, **kwargs):
        if event == COMPILE_EVENT:
            compiles.append(duration)

    jax.monitoring.register_event_duration_secs_listener(listener)
    yield compiles
    jax.monitoring.unregister_event_duration_listener(listener)


def test_a_second_train_of_an_equal_static_config_compiles_nothing(tmp_path, count_compiles):
    # A config no other test builds: as in a fresh process, no component of it is built and
    # no small program of its shapes compiled before.
    config = dataclasses.replace(TINY, hidden_sizes=(16, 12))
    first = train(config, HyperParams(), seed=0, out_dir=tmp_path / "a", progress=False)
    # init and the chunk, and nothing eager before them (each would be a compile of its own)
    assert len(count_compiles) == 2
    count_compiles.clear()
    second = train(
        config, HyperParams(ent_coef=0.01, lr=1e-3), seed=5, out_dir=tmp_path / "b", progress=False
    )
    assert count_compiles == []
    assert second.compile_s < first.compile_s
    # The reused program ran the second run's own seed and hyperparameters.
    assert not np.array_equal(first.state.params, second.state.params)
    alone = train(
        config, HyperParams(ent_coef=0.01, lr=1e-3), seed=5, out_dir=tmp_path / "c", progress=False
    )
    np.testing.assert_array_equal(second.state.params, alone.state.params)


def test_another_static_config_gets_its_own_program(monkeypatch):
    # What is kept under which key is the subject, not compiling: `_compile` is a stand-in
    # that records what it was asked for (the test above runs the real one).
    monkeypatch.setattr(jax_program, "KEPT", KeptPrograms())
    built = []
    monkeypatch.setattr(jax_program, "_compile", lambda config, *_: built.append(config))
    wider = dataclasses.replace(TINY, hidden_sizes=(8, 8))
    keys = jax.random.split(jax.random.key(0), 2)
    for config, hparams in [
        (TINY, HyperParams()),
        (TINY, HyperParams(lr=1e-3, ent_coef=0.01)),  # traced: the same program
        (wider, HyperParams()),  # other shapes: a program of its own
    ]:
        jax_program.compile_pair(config, keys, hparams, length=2)
    assert [c.hidden_sizes for c in built] == [TINY.hidden_sizes, (8, 8)]
    jax_program.compile_pair(TINY, keys[:1], HyperParams(), length=2)  # another agent count
    jax_program.compile_pair(TINY, keys, HyperParams(), length=3)  # another chunk length
    assert len(built) == 4


def test_the_gymnasium_backend_reuses_its_compiled_pieces(tmp_path, count_compiles):
    config = dataclasses.replace(TINY, env_backend="gymnasium")
    first = train(config, HyperParams(), seed=0, out_dir=tmp_path / "a", progress=False)
    assert (config, False) in gymnasium_program.KEPT.keys()
    count_compiles.clear()
    again = train(config, HyperParams(), seed=0, out_dir=tmp_path / "b", progress=False)
    assert count_compiles == [], "a second gymnasium-backend run compiled again"
    np.testing.assert_array_equal(first.state.params, again.state.params)
    other = train(config, HyperParams(), seed=1, out_dir=tmp_path / "c", progress=False)
    assert not np.array_equal(first.state.params, other.state.params)


def test_the_kept_programs_are_bounded():
    # The LRU itself, with stand-ins for programs: what it keeps is what the backends reuse
    # (the tests above), so no real compile is needed to count what it drops.
    assert isinstance(jax_program.KEPT, KeptPrograms)
    assert isinstance(gymnasium_program.KEPT, KeptPrograms)
    assert jax_program.KEPT.limit >= 1
    built = []
    kept = KeptPrograms(limit=2)

    def build(name):
        return lambda: built.append(name) or f"program {name}"

    assert kept.get("a", build("a")) == "program a"
    assert kept.get("b", build("b")) == "program b"
    assert kept.get("a", build("a")) == "program a"  # kept: not built again, now the newest
    assert kept.get("c", build("c")) == "program c"  # over the limit: the oldest (b) goes
    assert built == ["a", "b", "c"] and kept.keys() == ["a", "c"]
    assert kept.get("b", build("b")) == "program b" and built[-1] == "b"  # built again


def _host_bits(tree) -> list[np.ndarray]:
    """Every leaf as a numpy array (typed keys as their data), copied off the device."""
    leaves = []
    for leaf in jax.tree_util.tree_leaves(tree):
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        leaves.append(np.array(leaf))
    return leaves


@pytest.mark.parametrize("env_id", env_params(envs.registered_ids()))
def test_init_compiled_with_jaxppos_options_has_the_bits_of_xlas_defaults(env_id):
    """Init is compiled with options of jaxppo's own (less of LLVM's time); its state is bit
    for bit the one XLA's defaults compile, for every native env."""
    from jaxppo.store.spec import RunSpec, member_inputs

    config = dataclasses.replace(TINY, env=env_id, hidden_sizes=(64, 64))
    spec = RunSpec(config, HyperParams(), 0, 2, ()).validate()
    keys, hparams = member_inputs(spec)
    init, _ = jax_program.program_functions(config, 2)
    assert jax_program.INIT_COMPILER_OPTIONS, "no options of jaxppo's own: nothing compared"
    states = [
        _host_bits(jax.jit(init).lower(keys, hparams).compile(options)(keys, hparams))
        for options in ({}, jax_program.INIT_COMPILER_OPTIONS)
    ]
    for ours, xlas in zip(*states, strict=True):
        np.testing.assert_array_equal(ours, xlas)

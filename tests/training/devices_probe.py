"""`python -m tests.training.devices_probe OUT.json`, under forced host devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=4`): trains one tiny config on 1, 2 and 4
devices, agents split and data parallel, and writes what `test_devices` compares.

One process for all of them, so the compiles are shared and the devices are made once.
"""

import dataclasses
import json
import sys
import tempfile

import jax
import numpy as np

from jaxppo import train
from jaxppo.config import HyperParams
from jaxppo.ppo.placement import run_mesh
from jaxppo.store.spec import RunSpec, member_inputs
from jaxppo.training.jax_program import compile_pair
from tests.helpers import TINY_RUN

CONFIG = dataclasses.replace(TINY_RUN, total_steps=12 * 512, hidden_sizes=(16,))
RECURRENT = dataclasses.replace(
    CONFIG, env="CartPole-v1", memory="gru", num_envs=8, num_steps=32, minibatch_size=128
)


def trained(config, seeds: int, **where) -> dict:
    """Every agent's final parameters and metrics rows after training `config` on `where`."""
    config = dataclasses.replace(config, **where)
    with tempfile.TemporaryDirectory() as out:
        result = train(config, HyperParams(), 0, out, num_seeds=seeds, progress=False)
        return {
            "params": np.asarray(result.state.params).tolist(),
            "returns": np.asarray(result.metrics["episode_return"]).tolist(),
            "obs_devices": len(result.state.env.obs.sharding.device_set),
        }


def chunk_text(config, seeds: int) -> str:
    """The compiled chunk's HLO: a data-parallel one reduces across its devices."""
    spec = RunSpec(config.resolved(), HyperParams(), 0, seeds)
    keys, hparams = member_inputs(spec)
    return compile_pair(spec.config, keys, hparams, 1).chunk.as_text()


def main(path: str) -> None:
    assert jax.local_device_count() == 4, jax.devices()
    report = {
        "devices": jax.local_device_count(),
        "mesh_2": run_mesh(dataclasses.replace(CONFIG, devices=2)).devices.size,
    }
    for devices in (1, 2, 4, 0):
        report[f"agents_{devices}"] = trained(CONFIG, 4, devices=devices)
    report["pair_1"] = trained(CONFIG, 2, devices=1)
    report["pair_2"] = trained(CONFIG, 2, devices=2)  # one agent per device
    for devices in (1, 2, 4):
        parallel = devices > 1
        report[f"data_{devices}"] = trained(CONFIG, 1, devices=devices, data_parallel=parallel)
    for devices in (1, 2):
        report[f"memory_{devices}"] = trained(
            RECURRENT, 1, devices=devices, data_parallel=devices > 1
        )
    text = chunk_text(dataclasses.replace(CONFIG, devices=4, data_parallel=True), 1)
    report["data_4_reduces"] = "all-reduce" in text
    text = chunk_text(dataclasses.replace(CONFIG, devices=4), 4)
    report["agents_4_reduces"] = "all-reduce" in text
    with open(path, "w") as f:
        json.dump(report, f)


if __name__ == "__main__":
    main(sys.argv[1])

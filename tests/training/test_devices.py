"""A run over several devices (`--devices`, `--data-parallel`), on a CPU's forced host devices:
each agent's bits equal one device's, data parallel equals one device within float32
rounding, a run resumes on another device count, and what cannot work is one line.

Forced devices exist only in a process started with `XLA_FLAGS`, so these run as
subprocesses (`integration`); one probe process trains every layout the comparisons need.
"""

import csv
import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import TINY_RUN_FLAGS as TINY
from tests.launch import ROOT, environment, in_process_error, jaxppo, one_line_error


def forced(count: int) -> dict[str, str]:
    return {"XLA_FLAGS": f"--xla_force_host_platform_device_count={count}"}


# Data parallel sums each gradient and statistic in another order than one device does; over
# the probe's updates the parameters stay this close (they are of order 1).
DATA_PARALLEL_ATOL = 1e-6


@pytest.fixture(scope="module")
def probe(tmp_path_factory):
    out = tmp_path_factory.mktemp("devices") / "probe.json"
    command = [sys.executable, "-m", "tests.training.devices_probe", str(out)]
    proc = subprocess.run(
        command, cwd=ROOT, env=environment(forced(4)), capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(out.read_text())
    return {k: {**v, "params": np.asarray(v["params"])} if isinstance(v, dict) else v
            for k, v in report.items()}  # fmt: skip


@pytest.mark.integration
@pytest.mark.parametrize("devices", [2, 4, 0], ids=["2", "4", "all"])
def test_agents_split_over_devices_equal_one_device_bit_for_bit(probe, devices):
    one, many = probe["agents_1"], probe[f"agents_{devices}"]
    assert many["obs_devices"] == (devices or 4)  # the agents' state lives on every device
    assert np.array_equal(one["params"], many["params"])
    assert one["returns"] == many["returns"]
    assert not probe["agents_4_reduces"]  # nothing crosses devices


@pytest.mark.integration
def test_one_agent_per_device_is_the_same_agent_as_beside_others(probe):
    # Two agents over two devices: each device trains a stack of one (`stacking._alone`).
    assert np.array_equal(probe["pair_2"]["params"], probe["pair_1"]["params"])
    assert np.array_equal(probe["pair_1"]["params"], probe["agents_1"]["params"][:2])


@pytest.mark.integration
@pytest.mark.parametrize("name", ["data_2", "data_4", "memory_2"])
def test_data_parallel_equals_one_device_within_float32_rounding(probe, name):
    one = probe[name.split("_")[0] + "_1"]
    split = probe[name]
    assert split["obs_devices"] == int(name[-1])  # each device holds its share of the envs
    np.testing.assert_allclose(split["params"], one["params"], rtol=0, atol=DATA_PARALLEL_ATOL)
    assert probe["data_4_reduces"]  # the gradients are reduced across devices, not recomputed


@pytest.mark.integration
def test_a_run_killed_on_4_devices_resumes_on_2_as_the_uninterrupted_run(tmp_path):
    flags = [*TINY, "--num-seeds", "4", "--hidden-sizes", "16"]
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    assert jaxppo("train", *flags, "--out", whole).returncode == 0
    proc = jaxppo(
        "train", *flags, "--devices", "4", "--out", killed, env=forced(4), kill_at="after-metrics:3"
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    proc = jaxppo("train", "--resume", killed, "--devices", "2", env=forced(4))
    assert proc.returncode == 0, proc.stderr[-2000:]
    with (killed / "metrics.csv").open() as f, (whole / "metrics.csv").open() as g:
        ours, ref = list(csv.DictReader(f)), list(csv.DictReader(g))
    assert len(ours) == len(ref) > 0
    for a, b in zip(ours, ref, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"
        }


_REFUSED = [
    (["--devices", "4"], "devices: 4 asked for, but this process has 2 (cpu); a CPU shows 4"),
    (["--devices", "all", "--num-seeds", "3"], "3 agents (3 seed(s) x 1 combination(s)) do not"),
    (["--devices", "2", "--processes", "2", "--num-seeds", "2"], "devices and processes"),
    (["--devices", "all", "--data-parallel", "--num-envs", "3", "--minibatch-size", "128"],
     "data_parallel: num_envs 3 does not split evenly over 2 devices"),
    (["--devices", "2", "--data-parallel", "--minibatch-size", "1"],
     "a minibatch's 1 samples do not split evenly over 2 devices"),
]  # fmt: skip


@pytest.mark.integration
@pytest.mark.parametrize("flags, said", _REFUSED, ids=[" ".join(f) for f, _ in _REFUSED])
def test_what_the_devices_cannot_do_is_one_line_and_writes_nothing(tmp_path, flags, said):
    run = tmp_path / "run"
    proc = jaxppo("train", *TINY, *flags, "--out", run, env=forced(2))
    assert said in one_line_error(proc, 2)
    assert not run.exists()


@pytest.mark.parametrize(
    "flags, said",
    [
        (["--data-parallel"], "data_parallel splits an agent over devices: set devices"),
        (["--env", "gym:CartPole-v1", "--devices", "2"], "devices needs env_backend jax"),
        (["--devices", "-1"], "devices must be a positive integer or all, got -1"),
    ],
)
def test_device_fields_that_cannot_work_are_one_line(tmp_path, flags, said, capsys):
    line = in_process_error(capsys, "train", *TINY, *flags, "--out", tmp_path / "run")
    assert said in line, line

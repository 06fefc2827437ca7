"""A run over several devices (`--devices`, `--data-parallel`), on a CPU's forced host devices:
each agent's bits equal one device's, data parallel equals one device within float32
rounding, a run resumes on another device count, and what cannot work is one line.

Forced devices exist only in a process started with `XLA_FLAGS`, so these run as
subprocesses (`integration`); one probe process trains every layout the comparisons need.
"""

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import TINY_RUN_FLAGS as TINY
from tests.helpers import timeless_rows
from tests.launch import (
    ROOT,
    environment,
    in_process_error,
    jaxppo,
    loopback_job,
    one_line_error,
    start,
)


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


FOUR = [*TINY, "--num-seeds", "4", "--hidden-sizes", "16"]  # four agents, tiny


@pytest.fixture(scope="module")
def one_device(tmp_path_factory):
    """FOUR trained on one device, in a process of its own."""
    run = tmp_path_factory.mktemp("one-device") / "run"
    proc = jaxppo("train", *FOUR, "--out", run)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return run


def _rows(run) -> list[dict]:
    """metrics.csv's rows without their wall-clock column, by agent then update (a merged
    job's file is in its own order)."""
    rows = timeless_rows(run)
    return sorted(rows, key=lambda r: (int(r["combo"]), int(r["seed"]), int(r["update"])))


@pytest.mark.integration
def test_a_run_killed_on_4_devices_resumes_on_2_as_the_uninterrupted_run(tmp_path, one_device):
    flags, killed = FOUR, tmp_path / "killed"
    proc = jaxppo(
        "train", *flags, "--devices", "4", "--out", killed, env=forced(4), kill_at="after-metrics:3"
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr[-2000:]
    proc = jaxppo("train", "--resume", killed, "--devices", "2", env=forced(4))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert _rows(killed) == _rows(one_device) != []


@pytest.mark.integration
def test_a_jax_distributed_job_splits_each_hosts_share_over_its_devices(tmp_path, one_device):
    # Two processes of two devices each: each share of two agents spans its own devices.
    out, cluster = tmp_path / "job", loopback_job()
    procs = [
        start(
            "train",
            *FOUR,
            "--devices",
            "all",
            "--out",
            out,
            *cluster,
            "--process-id",
            i,
            env=forced(2),
        )  # fmt: skip
        for i in (1, 0)
    ]
    outputs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs[1][1][-2000:]
    assert _rows(out) == _rows(one_device)


@pytest.mark.integration
def test_a_hosts_share_that_does_not_split_over_its_devices_is_refused_by_every_process(tmp_path):
    cluster = loopback_job()
    flags = [*TINY, "--num-seeds", "2", "--devices", "2", "--out", tmp_path / "job", *cluster]
    procs = [start("train", *flags, "--process-id", i, env=forced(2)) for i in (1, 0)]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        done = subprocess.CompletedProcess(proc.args, proc.returncode, "", err)
        line = one_line_error(done, 2)
        assert "devices: 1 agents per process of 2" in line and "over 2 devices" in line, line
    assert not (tmp_path / "job").exists()


_REFUSED = [
    (["--devices", "4"], "devices: 4 asked for, but this process has 2 (cpu); a CPU shows 4"),
    (["--devices", "all", "--num-seeds", "3"],
     "3 agents (3 seed(s) x 1 combination(s) in all) do not split evenly over 2 devices"),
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


def test_each_device_must_hold_its_share_of_the_run():
    from jaxppo.errors import ConfigError
    from jaxppo.ppo.memory import estimate_training
    from jaxppo.training import devices
    from tests.helpers import TINY_RUN

    class SmallGpu:  # a device that says how much memory it has
        platform = "gpu"

        def memory_stats(self):
            return {"bytes_limit": 1024}

    # Agents split: a device holds its share of the agents; data parallel: every agent's
    # parameters, and its share of each one's batch.
    assert devices.per_device_bytes(TINY_RUN, 4, 2) == estimate_training(TINY_RUN, 2).total
    parallel = TINY_RUN.replace(devices=2, data_parallel=True)
    whole = estimate_training(parallel, 1).total
    assert whole / 2 < devices.per_device_bytes(parallel, 1, 2) < whole
    with pytest.raises(ConfigError, match="each of the 2 devices needs about .* GiB but has"):
        devices._check_device_memory(TINY_RUN, 4, 2, SmallGpu())
    devices._check_device_memory(TINY_RUN, 4, 2, object())  # no statistics: nothing to check


@pytest.mark.parametrize("config", ["fast", "CartPole-v1"])
def test_train_takes_devices_for_a_preset_or_env_named_too(tmp_path, config):
    # This process has one device: the refusal shows that `devices` reached the run.
    from jaxppo.errors import ConfigError
    from jaxppo.training.trainer import train

    with pytest.raises(ConfigError, match="devices: 2 asked for, but this process has 1"):
        train(config, out_dir=tmp_path / "run", devices=2, progress=False)
    assert not (tmp_path / "run").exists()

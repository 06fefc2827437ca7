"""The `devices` rows' bookkeeping: which flags each process gets and what it is compared
with (the processes themselves are `tests/training/test_devices.py`'s subject)."""

import numpy as np

from jaxppo.harness import devices


def test_each_row_is_compared_with_the_same_agents_on_one_device(monkeypatch):
    calls = []

    def fake_train(args, forced, out):
        calls.append((args, forced))
        count = int(args[args.index("--num-seeds") + 1])
        where = int(args[args.index("--devices") + 1])
        params = np.ones((count, 3), np.float32)
        if "--data-parallel" in args:
            params[0, 0] += 1e-7  # another order of sums
        summary = {"compile_s": 1.0, "steady_sps": 10.0, "total_env_steps": 100 * count}
        summary["final_return"] = -150.0
        return summary, params, 2.0 * where

    monkeypatch.setattr(devices, "_train", fake_train)
    rows = devices.device_rows(1024, agents=(4,), devices=(1, 2))
    assert [(r["layout"], r["agents"], r["devices"]) for r in rows] == [
        ("agents split", 4, 1), ("agents split", 4, 2),
        ("data parallel", 1, 1), ("data parallel", 1, 2),
    ]  # fmt: skip
    assert [r["bit_identical"] for r in rows] == [True, True, True, False]
    assert rows[3]["max_abs_diff"] > 0 and rows[1]["max_abs_diff"] == 0
    assert rows[1]["agents_per_s"] == 4 / 4.0
    assert ["--data-parallel" in args for args, _ in calls] == [False, False, False, True]
    assert {forced for _, forced in calls} == {2}  # every process sees the same devices
    assert "| agents split | 2 | 4 |" in devices.device_table(rows)

"""The machine: the cores this process may use, and what every benchmark row records about
it (versions, XLA flags, CPU model, cores, date)."""

from __future__ import annotations

import datetime
import os
import platform


def available_cores() -> list[int]:
    """The cores this process may run on (its affinity, which a launcher or `taskset` may
    have narrowed: what it can use, unlike `os.cpu_count()`, which counts the machine's)."""
    return sorted(os.sched_getaffinity(0))


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict[str, str]:
    import jax
    import jaxlib

    return {
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", "") or "(none)",
        "cpu": cpu_model(),
        "cores": str(len(available_cores())),
    }


def describe(info: dict[str, str]) -> str:
    return "; ".join(f"{k} {v}" for k, v in info.items())

"""Scaling rows of `jaxppo bench`: seeds on one core and on every core, a sweep, two hosts.

Every row is measured the way a user runs it: seeds through the driver's own compiled program
(`seed_layout` map, or vmap for comparison) in processes pinned to cores, the sweep and the
two-process `jax.distributed` job as whole `jaxppo` commands.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

from jaxppo.config import Config, HyperParams
from jaxppo.harness import training
from jaxppo.system.machine import available_cores


def _cores() -> int:
    return len(available_cores())


def seed_rows(
    config: Config,
    hparams: HyperParams,
    seeds: tuple[int, ...],
    updates: int,
    layouts: tuple[str, ...] = ("map", "vmap"),
    warm_up: bool = True,
):
    """Aggregate steady SPS for each seed count: one pinned process on one core (each of
    `layouts`), and all cores (one pinned process per core, the default of `jaxppo train`).

    `warm_up` runs a throwaway first round: the first pinned processes of a benchmark have run
    up to 2.5x slower than every later round (whatever is still settling), which would skew a
    table meant to be quoted; a first look skips it."""
    if warm_up:
        training.measure_processes(config, hparams, _cores(), updates, processes=_cores())
    rows = []
    for layout in layouts:
        layout_config = dataclasses.replace(config, seed_layout=layout)
        for n in seeds:
            row = training.measure_processes(layout_config, hparams, n, updates, processes=1)
            rows.append({**row, "layout": f"{layout}, 1 process on 1 core"})
    cores = _cores()
    for n in seeds:
        if n % cores == 0 and cores > 1:
            row = training.measure_processes(config, hparams, n, updates, processes=cores)
            rows.append({**row, "layout": f"map, {cores} processes, 1 per core (default)"})
    one = rows[0]["steady_sps"]
    for row in rows:
        row["vs_one_seed"] = row["steady_sps"] / one
    return rows


def command_seed_rows(steps_per_seed: int, seeds: tuple[int, ...] = (1, 16)) -> list[dict]:
    """Seeds as a user trains them: whole `jaxppo train --num-seeds N` commands with the
    default processes and the compile cache off, at S and 2S steps per seed. The steady SPS
    is their difference, `N * S / (wall(2S) - wall(S))`: start-up, the compile, the wait of
    the later processes for the first one's compile and the merge cancel out."""
    rows = []
    for n in seeds:
        walls = []
        for steps in (steps_per_seed, 2 * steps_per_seed):
            args = ["--preset", "article", "--num-envs", "16", "--num-steps", "128"]
            args += ["--total-steps", str(steps), "--num-seeds", str(n)]
            walls.append(training.whole_process(args, cache_dir=None)["process_s"])
        sps = n * steps_per_seed / (walls[1] - walls[0])
        rows.append(
            {
                "layout": "jaxppo train, whole commands, default processes (S and 2S differenced)",
                "num_seeds": n,
                "steady_sps": sps,
                "per_seed_sps": sps / n,
                "wall_s": walls,
            }
        )
    for row in rows:
        row["vs_one_seed_own"] = row["steady_sps"] / rows[0]["steady_sps"]
    return rows


def rejax_seed_rows(updates: int, seeds: tuple[int, ...] = (1, 16)) -> list[dict]:
    """The peer row: rejax's own vmap over seeds (16 envs x 128), one process on one core.

    Empty when the rejax peer venv is missing (`bash benchmarks/peers/setup.sh rejax`).
    """
    from jaxppo.harness.peers import PeerRun, find_peers_dir, run_peer

    peers_dir = find_peers_dir()
    if peers_dir is None or not (peers_dir / ".venvs" / "rejax" / "bin" / "python").is_file():
        return []
    rows = []
    steps = str(updates * 2048)
    for n in seeds:
        args = (
            "--num-envs",
            "16",
            "--num-steps",
            "128",
            "--total-steps",
            steps,
            "--num-seeds",
            str(n),
        )
        row = run_peer(peers_dir, PeerRun("rejax", "rejax_ppo.py", args), cpus=[0])
        if "error" in row:
            continue
        rows.append(
            {
                "layout": "rejax vmap, 1 process on 1 core (peer)",
                "num_seeds": n,
                "steady_sps": row["steady_sps"],
                "per_seed_sps": row["steady_sps"] / n,
                "compile_s": row.get("compile_s"),
                "versions": row.get("versions"),
            }
        )
    if rows:
        for row in rows:
            row["vs_one_seed_own"] = row["steady_sps"] / rows[0]["steady_sps"]
    return rows


def _jaxppo(args: list[str], env: dict | None = None, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "jaxppo", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
        **kwargs,
    )


def _article_flags(total_steps: int) -> list[str]:
    return ["--preset", "article", "--num-envs", "16", "--num-steps", "128",
            "--total-steps", str(total_steps), "--no-progress"]  # fmt: skip


def sweep_row(total_steps: int, num_seeds: int = 4) -> dict:
    """`jaxppo sweep --lr 1e-4,3e-4,1e-3 --ent-coef 0,0.01 --num-seeds 4`: 24 agents."""
    with tempfile.TemporaryDirectory() as out:
        grid = ["--lr", "1e-4,3e-4,1e-3", "--ent-coef", "0,0.01"]
        args = ["sweep", *_article_flags(total_steps), *grid, "--num-seeds", str(num_seeds)]
        args += ["--out", f"{out}/s"]
        start = time.perf_counter()
        proc = _jaxppo(args, env={"JAXPPO_COMPILE_CACHE": f"{out}/cache"})
        _, err = proc.communicate(timeout=3600)
        wall = time.perf_counter() - start
        if proc.returncode:
            raise RuntimeError(f"jaxppo sweep failed: {err.strip().splitlines()[-1:]}")
        summary = json.loads(open(f"{out}/s/runs/all/summary.json").read())
    agents = 6 * num_seeds
    steps = summary["env_steps"] * agents
    return {
        "what": f"sweep 3 lr x 2 ent_coef x {num_seeds} seeds ({agents} agents, one compile)",
        "wall_s": wall,
        "steps": steps,
        "sps": steps / wall,
        "steady_sps": summary["steady_sps"],
    }


def distributed_rows(total_steps: int, num_seeds: int = 4) -> list[dict]:
    """The same run as one process and as a two-process `jax.distributed` job on 127.0.0.1."""
    rows = []
    with tempfile.TemporaryDirectory() as out:
        base = ["train", *_article_flags(total_steps), "--num-seeds", str(num_seeds), "--json"]
        start = time.perf_counter()
        proc = _jaxppo([*base, "--processes", "1", "--out", f"{out}/one"])
        stdout, err = proc.communicate(timeout=3600)
        if proc.returncode:
            raise RuntimeError(f"jaxppo train failed: {err.strip().splitlines()[-1:]}")
        rows.append(_row("1 process", time.perf_counter() - start, json_summary(stdout)))
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        cluster = ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
        start = time.perf_counter()
        procs = [
            _jaxppo([*base, "--out", f"{out}/two", *cluster, "--process-id", str(i)])
            for i in (1, 0)
        ]
        outputs = [p.communicate(timeout=3600) for p in procs]
        if any(p.returncode for p in procs):
            raise RuntimeError(f"distributed job failed: {outputs[1][1].strip()[-300:]}")
        rows.append(
            _row("2 processes, jax.distributed on 127.0.0.1", time.perf_counter() - start,
                 json_summary(outputs[1][0]))
        )  # fmt: skip
    rows[1]["vs_one_process"] = rows[0]["wall_s"] / rows[1]["wall_s"]
    return rows


def json_summary(stdout: str) -> dict:
    """The `--json` summary line (JAX's distributed runtime may print lines of its own)."""
    return json.loads([line for line in stdout.splitlines() if line.startswith("{")][-1])


def _row(what: str, wall: float, summary: dict) -> dict:
    return {
        "what": what,
        "wall_s": wall,
        "steps": summary["total_env_steps"],
        "sps": summary["total_env_steps"] / wall,
        "steady_sps": summary["steady_sps"],
        "compile_s": summary["compile_s"],
    }


def tensorboard_cost(chunks: int = 25, updates_per_chunk: int = 40, agents: int = 1) -> dict:
    """What writing TensorBoard costs a run: `chunks` writes of `updates_per_chunk` rows per
    agent (the driver writes once per chunk, from host copies), into a temporary folder."""
    from jaxppo.config import to_dict
    from jaxppo.presets import PRESETS
    from jaxppo.store import metrics
    from jaxppo.store.tensorboard import TensorBoardLog

    names = metrics.COLUMNS
    members = [(0, seed) for seed in range(agents)]
    preset = PRESETS["fast"]
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        log = TensorBoardLog(out, members, to_dict(preset.config, preset.hparams))
        built = time.perf_counter() - start
        start = time.perf_counter()
        for c in range(chunks):
            rows = []
            for u in range(updates_per_chunk):
                update = c * updates_per_chunk + u + 1
                for combo, seed in members:
                    row = dict.fromkeys(names, 0.5)
                    row.update(combo=combo, seed=seed, update=update, env_steps=update * 4096)
                    row["wall_s"] = f"{0.01 * update:.3f}"
                    rows.append(row)
            log.write(rows)
        log.close()
        written = time.perf_counter() - start
    return {
        "agents": agents,
        "chunks": chunks,
        "rows": chunks * updates_per_chunk * agents,
        "setup_ms": 1e3 * built,
        "total_ms": 1e3 * written,
        "per_chunk_ms": 1e3 * written / chunks,
    }

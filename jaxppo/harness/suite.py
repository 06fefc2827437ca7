"""`jaxppo bench`: the whole benchmark, as tables on stdout and files in a results folder.

`--quick` is a first look in minutes: the article's workload in both layouts as whole processes,
seeds on one core and on every core, CartPole-v1 and env-only throughput of two envs, at small
sizes and without peers. `--full` adds the in-process compile, the vmap layout of seeds, a
sweep, a `jax.distributed` job, TensorBoard's cost, brax's task and the num_envs rows; it runs
the article's workload (1,048,576 steps) for jaxppo and for every peer whose venv exists, and
CartPole-v1 at the `cartpole` preset's total steps for jaxppo, rejax, SB3 and SBX. Its env-only
rows cover every registered env (gymnasium's classic control), against gymnax and gymnasium.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import tempfile
from pathlib import Path
from typing import NamedTuple

from jaxppo.harness import env_only, peers, scale, suite_report, training
from jaxppo.harness.devices import device_rows
from jaxppo.presets import PRESETS
from jaxppo.system.machine import describe, machine_info


class Plan(NamedTuple):
    total_steps: int  # whole-process training runs
    measure_updates: int  # updates per in-process timing
    seeds: tuple[int, ...]
    num_envs_sweep: tuple[int, ...]
    env_num_envs: tuple[int, ...]
    env_steps: int
    gym_steps: int
    run_peers: bool
    scale_steps: int  # env steps per agent of the sweep and jax.distributed rows
    brax_steps: int  # env steps of the brax-task rows (jaxppo and brax's own trainer)
    # env steps of the CartPole-v1 rows (at most the `cartpole` preset's total_steps, which
    # None means)
    cartpole_steps: int | None = None
    # env ids of the env-only rows; None: every registered env (`env_only.env_ids()`)
    env_ids: tuple[str, ...] | None = None
    # seed counts of the whole-command rows (`scale.command_seed_rows`, scale_steps per seed)
    command_seeds: tuple[int, ...] = (1, 16)
    # the seed layouts of one process (`scale.seed_rows`): map, the default, and vmap
    seed_layouts: tuple[str, ...] = ("map", "vmap")
    # the sections a first look leaves out, each a program or a command of its own: the
    # training rows' in-process compile, the sweep, jax.distributed, TensorBoard, brax's task
    # and the num_envs rows
    every_section: bool = True


PLANS = {
    "quick": Plan(
        65_536,
        4,
        (1, 2),
        (),
        (16, 4096),
        256,
        16,
        False,
        32_768,
        262_144,
        16_384,
        env_ids=("Pendulum-v1", "CartPole-v1"),
        command_seeds=(),  # the whole-command rows take a minute: --full only
        seed_layouts=("map",),
        every_section=False,
    ),
    "full": Plan(
        1_048_576,
        16,
        (1, 4, 16, 64),
        (1, 4, 16, 64, 256),
        (1, 16, 256, 4096),
        2048,
        64,
        True,
        262_144,
        2_000_000,
    ),
}
LAYOUTS = ((1, 2048), (16, 128))


def default_out_dir() -> Path:
    """`bench-results/<timestamp>`: a user's bench never lands among a clone's committed
    results (`benchmarks/results`, written with an explicit `--out`)."""
    return Path("bench-results") / datetime.datetime.now().strftime("%Y%m%d-%H%M%S")


def _say(text: str, progress: bool) -> None:
    if progress:
        print(text, flush=True)


def run(mode: str, out_dir: Path, peers_json: Path | None = None, progress: bool = True) -> str:
    """`jaxppo bench --quick|--full`: every section of `mode`'s plan, written to `out_dir` as
    `bench_<mode>.md`, `.json` and plots; returns the Markdown."""
    plan = PLANS[mode]
    info = machine_info()
    article = PRESETS["article"]
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict = {"mode": mode, "machine": info}
    saved_rows = json.loads(peers_json.read_text()) if peers_json is not None else None
    results.update(_training_rows(plan, article, saved_rows, info, progress))
    results["seeds"] = _seed_rows(plan, article, progress)
    if plan.every_section:
        results.update(_full_only_rows(plan, article, progress))
    results.update(_classic_rows(plan, saved_rows, info, progress))

    for section in SECTIONS:
        for row in results.get(section, ()):
            row.setdefault("machine", info)  # every row says where and when it was measured
    text = suite_report.render(results)
    (out_dir / f"bench_{mode}.md").write_text(text)
    (out_dir / f"bench_{mode}.json").write_text(json.dumps(results, indent=1) + "\n")
    suite_report.plots(results, out_dir, mode)
    return text


def _jaxppo_training_rows(plan: Plan, article, progress: bool) -> list[dict]:
    """The article's workload in both layouts, as a user runs it (cold, then warm) and, in
    the full plan, in-process for its compile time."""
    rows = []
    cache = tempfile.mkdtemp(prefix="jaxppo-bench-cache-")
    for num_envs, num_steps in LAYOUTS:
        layout = f"{num_envs} env x {num_steps}"
        _say(f"training, {layout} ...", progress)
        args = [
            "--preset",
            "article",
            "--num-envs",
            str(num_envs),
            "--num-steps",
            str(num_steps),
            "--total-steps",
            str(plan.total_steps),
        ]
        cold = training.whole_process(args, cache_dir=f"{cache}/{num_envs}")
        warm = training.whole_process(args, cache_dir=f"{cache}/{num_envs}")
        config = dataclasses.replace(article.config, num_envs=num_envs, num_steps=num_steps)
        if plan.every_section:
            inproc = training.measure(config, article.hparams, 1, plan.measure_updates)
        else:  # what the cold process reported: everything before its first update
            inproc = cold
        rows.append(
            {
                "system": "jaxppo",
                "layout": layout,
                "steps": cold["steps"],
                "process_s": cold["process_s"],
                "warm_process_s": warm["process_s"],
                "compile_s": inproc["compile_s"],
                "steady_sps": cold["steady_sps"],
            }
        )
    return rows


def _training_rows(plan: Plan, article, saved_rows, info: dict, progress: bool) -> dict:
    """The training section: jaxppo's rows and the peers' (run now, or the article's rows of
    `saved_rows`), each with its stack and its time against jaxppo's in the same layout."""
    rows = _jaxppo_training_rows(plan, article, progress)
    peer_rows = []
    if saved_rows is not None:  # the article's rows here, CartPole's in their own table
        peer_rows = [r for r in saved_rows if r.get("env", "Pendulum-v1") == "Pendulum-v1"]
    elif plan.run_peers:
        peers_dir = peers.find_peers_dir()
        for run_spec in peers.peer_runs(plan.total_steps) if peers_dir else []:
            _say(f"peer {run_spec.name} {' '.join(run_spec.args)} ...", progress)
            peer_rows.append(peers.run_peer(peers_dir, run_spec))
    rows += [row for row in peer_rows if "error" not in row]
    for row in rows:
        versions = row.get("versions") or {"jax": info["jax"]}
        row["stack"] = ", ".join(f"{k} {v}" for k, v in versions.items() if k != "gymnasium")
    baseline = {r["layout"]: r["process_s"] for r in rows if r["system"] == "jaxppo"}
    for row in rows:
        ours = baseline.get(row["layout"]) or baseline.get("1 env x 2048")
        row["jaxppo_speedup"] = row["process_s"] / ours if ours else None
    return {"training": rows, "peer_errors": [r for r in peer_rows if "error" in r]}


def _seed_rows(plan: Plan, article, progress: bool) -> list[dict]:
    """Scaling: seeds on one core and on all cores (in-process and as commands), rejax's."""
    _say("scaling ...", progress)
    seed_config = dataclasses.replace(article.config, num_envs=16, num_steps=128)
    seed_rows = scale.seed_rows(
        seed_config,
        article.hparams,
        plan.seeds,
        plan.measure_updates,
        layouts=plan.seed_layouts,
        warm_up=plan.every_section,
    )
    if plan.command_seeds:
        seed_rows += scale.command_seed_rows(plan.scale_steps, plan.command_seeds)
    if plan.run_peers:
        seed_rows += scale.rejax_seed_rows(plan.measure_updates)
    for row in seed_rows:  # every row against jaxppo's one seed on one core
        row.setdefault("vs_one_seed", row["steady_sps"] / seed_rows[0]["steady_sps"])
    return seed_rows


# The sections of `run`'s results whose rows carry the machine they were measured on.
SECTIONS = (
    "training", "seeds", "sweep", "distributed", "devices", "tensorboard", "brax", "num_envs",
)  # fmt: skip


def _full_only_rows(plan: Plan, article, progress: bool) -> dict:
    """The sections `--quick` leaves out: a sweep, a jax.distributed job, a run over two
    devices, num_envs at a 2048-step batch, TensorBoard's cost and brax's task."""
    _say("sweep, jax.distributed and devices ...", progress)
    results = {
        "sweep": [scale.sweep_row(plan.scale_steps)],
        "distributed": scale.distributed_rows(plan.scale_steps),
        "devices": device_rows(plan.scale_steps, agents=(4,), devices=(1, 2)),
    }
    results["num_envs"] = [
        training.measure(
            dataclasses.replace(article.config, num_envs=n, num_steps=2048 // n),
            article.hparams,
            1,
            plan.measure_updates,
        )
        for n in plan.num_envs_sweep
    ]
    results["tensorboard"] = [scale.tensorboard_cost(agents=n) for n in (1, 16)]
    _say("brax task ...", progress)
    results["brax"] = _brax_rows(plan)
    return results


def _classic_rows(plan: Plan, saved_rows: list[dict] | None, info: dict, progress: bool):
    """The classic-control rows: CartPole-v1 against its peers, and env-only throughput of
    every native env against gymnax's and gymnasium's."""
    _say("CartPole-v1 ...", progress)
    cartpole_saved = None
    if saved_rows is not None:
        cartpole_saved = [r for r in saved_rows if r.get("env") == "CartPole-v1"]
    cartpole, errors = _cartpole_rows(plan, cartpole_saved, progress)
    for row in cartpole:
        versions = row.get("versions") or {"jax": info["jax"]}
        row["stack"] = ", ".join(f"{k} {v}" for k, v in versions.items() if k != "gymnasium")
    _say("env-only ...", progress)
    env_rows = env_only.env_only_rows(
        plan.env_num_envs, plan.env_steps, plan.gym_steps, plan.env_ids or env_only.env_ids()
    )
    for row in (*cartpole, *env_rows):
        row.setdefault("machine", info)  # every row says where and when it was measured
    return {"cartpole": cartpole, "cartpole_peer_errors": errors, "env_only": env_rows}


def run_classic(
    mode: str, out_dir: Path, peers_json: Path | None = None, progress: bool = True
) -> str:
    """`jaxppo bench --classic`: the classic-control rows alone (CartPole-v1 against its peers,
    env-only throughput of every env), written as `classic_<mode>.md`, `.json` and plots."""
    plan = PLANS[mode]
    info = machine_info()
    out_dir.mkdir(parents=True, exist_ok=True)
    saved_rows = json.loads(peers_json.read_text()) if peers_json is not None else None
    results: dict = {"mode": mode, "machine": info}
    results.update(_classic_rows(plan, saved_rows, info, progress))
    parts = [
        f"# jaxppo bench --{mode} --classic",
        "",
        "Machine: " + describe(info),
        "",
        *suite_report.cartpole_section(results),
        *suite_report.env_only_section(results["env_only"]),
    ]
    text = "\n".join(parts)
    (out_dir / f"classic_{mode}.md").write_text(text)
    (out_dir / f"classic_{mode}.json").write_text(json.dumps(results, indent=1) + "\n")
    suite_report.classic_plots(results, out_dir, mode, prefix="classic_")
    return text


# The hyperparameters each CartPole-v1 row trains with (by the peer's script).
CARTPOLE_RECIPES = {
    "jaxppo": "jaxppo's cartpole preset",
    "rejax PPO": "jaxppo's cartpole preset, as far as rejax takes it",
    "Stable-Baselines3 PPO (1 thread)": "rl-zoo's tuned CartPole-v1",
    "SBX PPO": "rl-zoo's tuned CartPole-v1",
}


def _cartpole_rows(
    plan: Plan, saved: list[dict] | None, progress: bool
) -> tuple[list[dict], list[dict]]:
    """jaxppo's `cartpole` preset as whole processes (`jaxppo train`, compile cache off, then
    `jaxppo eval --backend gymnasium`), and the CartPole-v1 peers at the same total steps
    (run here on `plan.run_peers`, or the `saved` rows). Returns (rows, peer error rows)."""
    preset = PRESETS["cartpole"]
    total = preset.config.total_steps
    if plan.cartpole_steps is not None:  # a smaller size, never more than the preset's
        total = min(plan.cartpole_steps, total)
    args = ["--preset", "cartpole", "--total-steps", str(total), "--json"]
    _say(f"jaxppo train {' '.join(args)} ...", progress)
    with tempfile.TemporaryDirectory(prefix="jaxppo-bench-cartpole-") as out:
        run_dir = Path(out) / "run"
        ours = training.whole_process(args, cache_dir=None, run_dir=run_dir)
        evaluation = training.eval_process(run_dir, backend="gymnasium", episodes=100)
    config = preset.config
    rows = [
        {
            "system": "jaxppo",
            "env": "CartPole-v1",
            "layout": f"{config.num_envs} env x {config.num_steps}",
            **ours,
            **evaluation,
            "command": "jaxppo train " + " ".join(args),
        }
    ]
    peer_rows = list(saved or [])
    if saved is None and plan.run_peers:
        peers_dir = peers.find_peers_dir()
        for run_spec in peers.cartpole_peer_runs(total, preset) if peers_dir else []:
            _say(f"peer {run_spec.name} {' '.join(run_spec.args)} ...", progress)
            peer_rows.append(peers.run_peer(peers_dir, run_spec))
    rows += [r for r in peer_rows if "error" not in r]
    base = rows[0]
    for row in rows:
        row.setdefault("recipe", CARTPOLE_RECIPES.get(row["system"]))
        # Whole-process seconds of the training alone: a peer's process ends with its
        # in-process evaluation (jaxppo's is a process of its own).
        row["train_process_s"] = row["process_s"] - (row.get("eval_s") or 0.0)
        per_step = row["train_process_s"] / row["steps"]
        row["process_vs_jaxppo"] = per_step / (base["train_process_s"] / base["steps"])
        row["sps_vs_jaxppo"] = base["steady_sps"] / row["steady_sps"]
    return rows, [r for r in peer_rows if "error" in r]


def _brax_rows(plan: Plan) -> list[dict]:
    """jaxppo (and, with the peers, brax's own PPO trainer) on brax's inverted_pendulum;
    empty when the brax extra is missing."""
    from jaxppo.harness import brax_task

    try:
        rows = [brax_task.measure_brax_task("brax:inverted_pendulum", plan.brax_steps)]
    except ValueError:  # no brax extra: the table says so
        return []
    peers_dir = peers.find_peers_dir()
    if plan.run_peers and peers_dir is not None:
        rows.append(
            brax_task.peer_brax_task(
                peers_dir, "brax:inverted_pendulum", plan.brax_steps, backend=rows[0]["backend"]
            )
        )
    return rows

"""The bench's report: Markdown sections and figures made from a results dict
(`suite.run`'s and `suite.run_classic`'s), with no measuring of its own."""

from __future__ import annotations

from pathlib import Path

from jaxppo.harness import env_only, report
from jaxppo.harness.devices import device_table
from jaxppo.system.machine import describe


def render(results: dict) -> str:
    parts = [
        f"# jaxppo bench --{results['mode']}",
        "",
        "Machine: " + describe(results["machine"]),
        "",
        "## Training: the article's workload (10 epochs of 64-sample minibatches, 64-64 tanh)",
        "",
        report.table(
            results["training"],
            [
                ("system", "system"),
                ("layout", "layout"),
                ("steps", "env steps"),
                ("process_s", "whole process s"),
                ("warm_process_s", "warm cache s"),
                ("compile_s", "compile s"),
                ("steady_sps", "steady SPS"),
                ("jaxppo_speedup", "jaxppo is x faster"),
                ("stack", "versions"),
            ],
        ),
    ]
    if results["peer_errors"]:
        parts += [
            "",
            "Peers not run: "
            + "; ".join(
                f"{r['system']} {r['layout']}: {r['error']}" for r in results["peer_errors"]
            ),
        ]
    parts += [
        "",
        "## Seeds (16 envs x 128 each, every process pinned to its own core)",
        "",
        "Compile s of a process includes its first (warming) run. The `jaxppo train` rows are "
        "whole commands (compile cache off) at S and 2S steps per seed: their steady SPS is "
        "the difference of the two, so start-up, compiles and the merge cancel; 'x its own one "
        "seed' compares them with the one-seed command measured the same way.",
        "",
        report.table(
            results["seeds"],
            [
                ("layout", "how"),
                ("num_seeds", "seeds"),
                ("steady_sps", "aggregate SPS"),
                ("per_seed_sps", "per-seed SPS"),
                ("vs_one_seed", "x jaxppo's one seed"),
                ("vs_one_seed_own", "x its own one seed"),
                ("compile_s", "compile s"),
            ],
        ),
        "",
    ]
    parts += _full_only_sections(results)
    parts += cartpole_section(results)
    parts += env_only_section(results["env_only"])
    return "\n".join(parts)


def _full_only_sections(results: dict) -> list[str]:
    """The sweep, jax.distributed, TensorBoard, brax and num_envs sections (`--full` only:
    a first look says so instead)."""
    if "sweep" not in results:
        return [
            "## Sweep, jax.distributed, devices, TensorBoard, brax's task, num_envs",
            "",
            "Not measured: `jaxppo bench --full` only (each is a program or a command of its own). "
            "The training rows' compile s is what the cold process reported before its first "
            "update (`--full`: init and the chunk compiled in this process).",
            "",
        ]
    return [
        "## A sweep and a two-process jax.distributed job (whole commands, 16 envs x 128)",
        "",
        report.table(
            results["sweep"] + results["distributed"],
            [
                ("what", "what"),
                ("steps", "env steps"),
                ("wall_s", "whole process s"),
                ("sps", "steps / wall s"),
                ("steady_sps", "steady SPS"),
                ("vs_one_process", "x one process"),
            ],
        ),
        "",
        "## What TensorBoard costs a run (written between chunks, from host copies)",
        "",
        report.table(
            results["tensorboard"],
            [
                ("agents", "agents"),
                ("chunks", "chunks"),
                ("rows", "rows"),
                ("setup_ms", "setup ms"),
                ("total_ms", "all writes ms"),
                ("per_chunk_ms", "per chunk ms"),
            ],
        ),
        "",
        *_devices_section(results),
        "## brax's inverted_pendulum: jaxppo and brax's own PPO trainer (whole processes)",
        "",
        _brax_table(results.get("brax", [])),
        "",
        "## num_envs at a 2048-step batch (one seed)",
        "",
        report.table(
            results["num_envs"],
            [
                ("num_envs", "num_envs"),
                ("num_steps", "num_steps"),
                ("steady_sps", "steady SPS"),
                ("compile_s", "compile s"),
            ],
        ),
        "",
    ]


def _devices_section(results: dict) -> list[str]:
    return [
        "## devices: 4 agents split over 1 and 2 devices, and one agent data parallel",
        "",
        "Whole cold processes; on a CPU the devices are forced host devices sharing its cores "
        "(`benchmarks/devices.py` says more).",
        "",
        device_table(results.get("devices", [])),
        "",
    ]


def cartpole_section(results: dict) -> list[str]:
    rows = results.get("cartpole", [])
    if not rows:
        return []
    ours = rows[0]
    parts = [
        "## CartPole-v1: jaxppo and its peers (whole processes)",
        "",
        f"jaxppo: `{ours['command']}` (compile cache off), then `jaxppo eval RUN --backend "
        "gymnasium`. rejax: the same preset's hyperparameters as far as rejax takes them "
        "(benchmarks/peers/rejax_ppo.py says what differs); SB3 and SBX: rl-zoo's tuned "
        "CartPole-v1 hyperparameters (hyperparams/ppo.yml). Final return: the mean of 100 "
        "deterministic gymnasium episodes (reset seeds 0-99) after training. Whole-process "
        "seconds leave out that evaluation; the ratios are per env step.",
        "",
        report.table(
            rows,
            [
                ("system", "system"),
                ("layout", "layout"),
                ("recipe", "hyperparameters"),
                ("steps", "env steps"),
                ("train_process_s", "whole process s"),
                ("compile_s", "compile/setup s"),
                ("train_s", "train s"),
                ("steady_sps", "steady SPS"),
                ("eval_mean", "final gymnasium return"),
                ("process_vs_jaxppo", "jaxppo is x faster (whole process)"),
                ("sps_vs_jaxppo", "jaxppo is x faster (steady SPS)"),
                ("stack", "versions"),
            ],
        ),
    ]
    errors = results.get("cartpole_peer_errors") or []
    if errors:
        parts += ["", "Peers not run: " + "; ".join(f"{r['system']}: {r['error']}" for r in errors)]
    elif len(rows) == 1:
        parts += ["", "No peer rows: --quick skips the peers (--full runs every installed one)."]
    return [*parts, ""]


def env_only_section(rows: list[dict]) -> list[str]:
    parts = []
    for env_id in dict.fromkeys(r.get("env", env_only.DEFAULT_ENV) for r in rows):
        env_rows = [r for r in rows if r.get("env", env_only.DEFAULT_ENV) == env_id]
        mode = env_rows[0].get("gymnasium_mode", "sync")
        parts += [
            f"## Env only: {env_id} (random actions, auto-reset)",
            "",
            f"gymnasium: `make_vec(vectorization_mode={mode!r})`.",
            "",
            report.table(
                env_rows,
                [
                    ("num_envs", "num_envs"),
                    ("jaxppo_sps", "jaxppo SPS"),
                    ("gymnax_sps", "gymnax SPS"),
                    ("gymnasium_sps", "gymnasium vector SPS"),
                    ("vs_gymnax", "x gymnax"),
                    ("vs_gymnasium", "x gymnasium"),
                ],
            ),
            "",
        ]
    if not any(r.get("gymnax_sps") for r in rows):
        notes = [r.get("gymnax_note") for r in rows if r.get("gymnax_note")]
        reason = notes[0] if notes else "gymnax is not installed (pip install -e '.[bench]')."
        parts += [f"gymnax columns: — because {reason}", ""]
    return parts


def _brax_table(rows: list[dict]) -> str:
    if not rows:
        return "Not measured: the brax extra is not installed (pip install -e '.[brax]')."
    from jaxppo.harness import brax_task

    return brax_task.table(rows)


def plots(results: dict, out_dir: Path, mode: str) -> None:
    rows = results["training"]
    labels = [f"{r['system']} ({r['layout']})" for r in rows]
    report.bar_chart(
        labels,
        [r["steps"] / r["process_s"] for r in rows],
        out_dir / f"training_sps_{mode}.png",
        "Article workload: env steps per second of the whole process",
        "steps / s (process wall, compile included)",
    )
    seeds = results["seeds"]
    layouts = {}
    for r in seeds:
        layouts.setdefault(r["layout"], ([], []))
        layouts[r["layout"]][0].append(r["num_seeds"])
        layouts[r["layout"]][1].append(r["steady_sps"])
    report.line_chart(
        layouts,
        out_dir / f"scaling_seeds_{mode}.png",
        "Seeds (16 envs x 128): aggregate steady SPS",
        "seeds",
        "steady SPS",
    )
    envs = results.get("num_envs")
    if envs:  # --full only
        report.line_chart(
            {"jaxppo": ([r["num_envs"] for r in envs], [r["steady_sps"] for r in envs])},
            out_dir / f"scaling_envs_{mode}.png",
            "num_envs at a 2048-step batch",
            "num_envs",
            "steady SPS",
        )
    classic_plots(results, out_dir, mode)


def classic_plots(results: dict, out_dir: Path, mode: str, prefix: str = "") -> None:
    """The env-only plot of every env and the CartPole-v1 bar chart."""
    for env_id in dict.fromkeys(r.get("env", env_only.DEFAULT_ENV) for r in results["env_only"]):
        env_rows = [r for r in results["env_only"] if r.get("env", env_only.DEFAULT_ENV) == env_id]
        xs = [r["num_envs"] for r in env_rows]
        vec_mode = env_rows[0].get("gymnasium_mode", "sync")
        series = {
            "jaxppo": (xs, [r["jaxppo_sps"] for r in env_rows]),
            f"gymnasium vector env ({vec_mode})": (xs, [r["gymnasium_sps"] for r in env_rows]),
        }
        if all(r["gymnax_sps"] for r in env_rows):
            series["gymnax"] = (xs, [r["gymnax_sps"] for r in env_rows])
        # Pendulum's plot keeps its old name; every other env's names its env.
        name = "" if env_id == env_only.DEFAULT_ENV else f"{env_id}_"
        report.line_chart(
            series,
            out_dir / f"{prefix}env_only_{name}{mode}.png",
            f"{env_id}, env steps only",
            "num_envs",
            "steps / s",
        )
    cartpole = results.get("cartpole", [])
    if cartpole:
        report.bar_chart(
            [
                f"{r['system']} ({r['layout']}), return {report.fmt(r.get('eval_mean'))}"
                for r in cartpole
            ],
            [r["steps"] / r["train_process_s"] for r in cartpole],
            out_dir / f"{prefix}cartpole_{mode}.png",
            "CartPole-v1: env steps per second of the whole process",
            "steps / s (process wall, compile included)",
        )

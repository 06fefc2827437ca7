"""Runs every peer once (the slow part of `jaxppo bench --full`) and saves the rows.

    python benchmarks/run_peers.py [--total-steps 1048576] [--cartpole-steps 100000]
    python benchmarks/run_peers.py --env CartPole-v1   # only those rows; the others are kept

Writes `benchmarks/results/peers.json`; `jaxppo bench --full` runs the same peers itself,
and `jaxppo bench --peers-json benchmarks/results/peers.json` reuses rows measured earlier.
"""

import argparse
import json
from pathlib import Path

from jaxppo.harness.peers import (
    cartpole_peer_runs,
    find_peers_dir,
    peer_runs,
    peer_versions,
    run_peer,
)
from jaxppo.presets import PRESETS
from jaxppo.system.machine import machine_info

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--total-steps", type=int, default=1_048_576)
parser.add_argument(
    "--cartpole-steps",
    type=int,
    default=PRESETS["cartpole"].config.total_steps,
    help="env steps of the CartPole-v1 peers (default: the cartpole preset's)",
)
parser.add_argument("--only", nargs="*", default=None, help="peer names to run")
parser.add_argument(
    "--env",
    choices=("Pendulum-v1", "CartPole-v1"),
    default=None,
    help="run only this env's peer rows (Pendulum-v1: the article's workload)",
)
parser.add_argument(
    "--out", type=Path, default=None, help="the rows' file (default benchmarks/results/peers.json)"
)
args = parser.parse_args()
peers_dir = find_peers_dir()
if peers_dir is None:
    raise SystemExit("no benchmarks/peers/setup.sh found: run from the repository root")
out = args.out or Path(__file__).parent / "results" / "peers.json"
# Re-running some peers (or one env's) keeps the other rows from the earlier run.
partial = args.only or args.env
rows = [r for r in json.loads(out.read_text())] if out.is_file() and partial else []
SYSTEM_TO_PEER = {
    "article PyTorch (1 thread)": "torch",
    "rejax PPO": "rejax",
    "brax PPO": "brax",
    "Stable-Baselines3 PPO (1 thread)": "sb3",
    "SBX PPO": "sbx",
}
for r in rows:
    r.setdefault("peer", SYSTEM_TO_PEER.get(r["system"], r["system"]))
    r.setdefault("versions", peer_versions(peers_dir, r["peer"]))


def selected(peer: str, env: str) -> bool:
    return (not args.only or peer in args.only) and (not args.env or env == args.env)


rows = [r for r in rows if not selected(r["peer"], r.get("env") or "Pendulum-v1")]
runs = [(run, "Pendulum-v1") for run in peer_runs(args.total_steps)]
runs += [
    (run, "CartPole-v1") for run in cartpole_peer_runs(args.cartpole_steps, PRESETS["cartpole"])
]
for run, env in runs:
    if not selected(run.name, env):
        continue
    row = {**run_peer(peers_dir, run), "peer": run.name, "machine": machine_info()}
    print(json.dumps(row), flush=True)
    rows.append(row)
out.parent.mkdir(exist_ok=True)
out.write_text(json.dumps(rows, indent=1) + "\n")

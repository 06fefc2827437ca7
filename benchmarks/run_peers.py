"""Runs every peer once (the slow part of `jaxppo bench --full`) and saves the rows.

    python benchmarks/run_peers.py [--total-steps 1048576] [--cartpole-steps 200000]

Writes `benchmarks/results/peers.json`; `jaxppo bench --full` runs the same peers itself,
and `jaxppo bench --peers-json benchmarks/results/peers.json` reuses rows measured earlier.
"""

import argparse
import json
from pathlib import Path

from jaxppo.config import PRESETS
from jaxppo.system.machine import machine_info
from jaxppo.system.peers import (
    cartpole_peer_runs,
    find_peers_dir,
    peer_runs,
    peer_versions,
    run_peer,
)

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--total-steps", type=int, default=1_048_576)
parser.add_argument(
    "--cartpole-steps",
    type=int,
    default=PRESETS["cartpole"].config.total_steps,
    help="env steps of the CartPole-v1 peers (default: the cartpole preset's)",
)
parser.add_argument("--only", nargs="*", default=None, help="peer names to run")
args = parser.parse_args()
peers_dir = find_peers_dir()
if peers_dir is None:
    raise SystemExit("no benchmarks/peers/setup.sh found: run from the repository root")
out = Path(__file__).parent / "results" / "peers.json"
# Re-running some peers keeps the others' rows from the earlier run.
rows = [r for r in json.loads(out.read_text())] if out.is_file() and args.only else []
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
rows = [r for r in rows if r["peer"] not in (args.only or [])]
runs = peer_runs(args.total_steps) + cartpole_peer_runs(args.cartpole_steps, PRESETS["cartpole"])
for run in runs:
    if args.only and run.name not in args.only:
        continue
    row = {**run_peer(peers_dir, run), "peer": run.name, "machine": machine_info()}
    print(json.dumps(row), flush=True)
    rows.append(row)
out.parent.mkdir(exist_ok=True)
out.write_text(json.dumps(rows, indent=1) + "\n")

"""rejax PPO on gymnax's Pendulum-v1 with the article's hyperparameters, as a benchmark peer.

rejax's own choices stay as they are and are reported: separate actor and critic MLPs, and
`max_grad_norm` applied element-wise (`optax.clip`), not to the global norm. Its periodic
evaluation is reduced to one at the end of training (`eval_freq = total steps`).

`--num-seeds N` trains N seeds (keys `seed`, `seed + 1`, ...) as one program: `algo.train`
vmapped over the keys, compiled once. `steady_sps` is then all seeds' steps together
(steps x seeds / train seconds).

    python rejax_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576 [--num-seeds 16]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import numpy as np
from rejax import PPO


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument("--num-steps", type=int, default=2048)
    parser.add_argument("--total-steps", type=int, default=1_048_576)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-seeds", type=int, default=1)
    args = parser.parse_args()
    if args.num_seeds < 1:
        parser.error("--num-seeds must be at least 1")

    batch = args.num_envs * args.num_steps
    algo = PPO.create(
        env="Pendulum-v1",
        num_envs=args.num_envs,
        num_steps=args.num_steps,
        num_minibatches=batch // 64,
        num_epochs=10,
        learning_rate=3e-4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_eps=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        max_grad_norm=0.5,
        total_timesteps=args.total_steps,
        eval_freq=args.total_steps,
        skip_initial_evaluation=True,
        agent_kwargs={"activation": "tanh"},
    )
    if args.num_seeds == 1:
        train = jax.jit(algo.train)
        key = jax.random.PRNGKey(args.seed)
    else:
        train = jax.jit(jax.vmap(algo.train))
        key = jax.vmap(jax.random.PRNGKey)(args.seed + np.arange(args.num_seeds))
    start = time.perf_counter()
    compiled = train.lower(key).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    train_state, evaluation = jax.block_until_ready(compiled(key))
    train_s = time.perf_counter() - start
    steps = int(np.ceil(args.total_steps / batch) * batch)
    _, returns = evaluation  # [evaluations, episodes], with a leading [seeds] axis if vmapped
    returns = np.asarray(returns).reshape(args.num_seeds, -1, np.shape(returns)[-1])
    row = {
        "system": "rejax PPO",
        "layout": f"{args.num_envs} env x {args.num_steps}",
        "steps": steps,
        "compile_s": compile_s,
        "train_s": train_s,
        "steady_sps": steps * args.num_seeds / train_s,
        "final_eval_return": float(np.mean(returns[:, -1])),
        "num_seeds": args.num_seeds,
    }
    if args.num_seeds > 1:
        row["final_eval_returns"] = [float(r) for r in returns[:, -1].mean(axis=-1)]
    print(json.dumps(row))


if __name__ == "__main__":
    main()

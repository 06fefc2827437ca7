"""rejax PPO on gymnax's Pendulum-v1 with the article's hyperparameters, as a benchmark peer.

rejax's own choices stay as they are and are reported: separate actor and critic MLPs, and
`max_grad_norm` applied element-wise (`optax.clip`), not to the global norm. Its periodic
evaluation is reduced to one at the end of training (`eval_freq = total steps`).

    python rejax_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576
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
    args = parser.parse_args()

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
    train = jax.jit(algo.train)
    key = jax.random.PRNGKey(args.seed)
    start = time.perf_counter()
    compiled = train.lower(key).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    train_state, evaluation = jax.block_until_ready(compiled(key))
    train_s = time.perf_counter() - start
    steps = int(np.ceil(args.total_steps / batch) * batch)
    _, returns = evaluation
    print(
        json.dumps(
            {
                "system": "rejax PPO",
                "layout": f"{args.num_envs} env x {args.num_steps}",
                "steps": steps,
                "compile_s": compile_s,
                "train_s": train_s,
                "steady_sps": steps / train_s,
                "final_eval_return": float(np.mean(returns[-1])),
            }
        )
    )


if __name__ == "__main__":
    main()

"""SBX ("Stable-Baselines3 in JAX") PPO with the article's hyperparameters, as a benchmark peer.

The same mapping as `sb3_ppo.py`: SB3's `PPO` arguments, `net_arch=[64, 64]` and a tanh
activation; SBX's own defaults are kept where the article is silent and are reported here:
separate actor and critic networks, each with its own Adam (eps 1e-5) and its own global-norm
clip (so `vf_coef` scales the critic's loss alone), flax's default init except an orthogonal
0.01 output layer only when `ortho_init` (off by default), and bootstrapping from the final
observation at time limits (SB3's rollout loop). The gradient step is jitted; rollouts,
the buffer and minibatching stay SB3's Python/NumPy code. One torch thread (the buffer).

    python sbx_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576 [--eval]
"""

from __future__ import annotations

import argparse
import json
import time

import flax.linen as nn
import gymnasium as gym
import numpy as np
import torch
from sbx import PPO
from stable_baselines3.common.env_util import make_vec_env


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument("--num-steps", type=int, default=2048)
    parser.add_argument("--total-steps", type=int, default=1_048_576)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)

    start = time.perf_counter()
    env = make_vec_env("Pendulum-v1", n_envs=args.num_envs, seed=args.seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=args.num_steps,
        batch_size=64,
        n_epochs=10,
        learning_rate=3e-4,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        ent_coef=0.01,
        vf_coef=0.5,
        max_grad_norm=0.5,
        policy_kwargs={"net_arch": [64, 64], "activation_fn": nn.tanh},
        seed=args.seed,
        verbose=0,
    )
    setup_s = time.perf_counter() - start
    # As in sb3_ppo.py, train_s is the whole learn() call: here it includes the first
    # traces and compiles of the jitted policy and update (SBX compiles lazily, inside learn).
    model.learn(total_timesteps=args.total_steps)
    train_s = time.perf_counter() - start - setup_s
    steps = model.num_timesteps
    out = {
        "system": "SBX PPO",
        "layout": f"{args.num_envs} env x {args.num_steps}",
        "steps": steps,
        "compile_s": setup_s,
        "train_s": train_s,
        "steady_sps": steps / train_s,
    }
    if args.eval:
        eval_env = gym.make("Pendulum-v1")
        totals = []
        for i in range(100):
            obs, _ = eval_env.reset(seed=i)
            total, done = 0.0, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, r, term, trunc, _ = eval_env.step(action)
                total += float(r)
                done = term or trunc
            totals.append(total)
        out["eval_mean"], out["eval_std"] = float(np.mean(totals)), float(np.std(totals))
    print(json.dumps(out))


if __name__ == "__main__":
    main()

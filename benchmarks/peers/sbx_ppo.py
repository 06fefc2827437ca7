"""SBX ("Stable-Baselines3 in JAX") PPO, as a benchmark peer: the article's hyperparameters on
Pendulum-v1 (the default), rl-zoo's tuned ones on CartPole-v1 (`--env CartPole-v1`).

Pendulum-v1: the same mapping as `sb3_ppo.py`: SB3's `PPO` arguments, `net_arch=[64, 64]` and
a tanh activation. CartPole-v1: the same rl-zoo entry as `sb3_ppo.py` (DLR-RM/rl-baselines3-zoo,
`hyperparams/ppo.yml`, `CartPole-v1:`: n_envs 8, MlpPolicy, n_steps 32, batch_size 256,
gae_lambda 0.8, gamma 0.98, n_epochs 20, ent_coef 0.0, learning_rate lin_1e-3, clip_range
lin_0.2), everything else SBX's default (vf_coef 0.5, max_grad_norm 0.5, 64-64 tanh).

SBX's own defaults are kept where the hyperparameters are silent and are reported here:
separate actor and critic networks, each with its own Adam (eps 1e-5) and its own global-norm
clip (so `vf_coef` scales the critic's loss alone), flax's default init except an orthogonal
0.01 output layer only when `ortho_init` (off by default), and bootstrapping from the final
observation at time limits (SB3's rollout loop). The gradient step is jitted; rollouts,
the buffer and minibatching stay SB3's Python/NumPy code. One torch thread (the buffer).
`--eval`: 100 deterministic gymnasium episodes (reset seeds 0..99).

    python sbx_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576 [--eval]
    python sbx_ppo.py --env CartPole-v1 --total-steps 200000 --eval
"""

from __future__ import annotations

import argparse
import json
import time

ENVS = ("Pendulum-v1", "CartPole-v1")
# (num_envs, num_steps) when the flags do not say.
LAYOUTS = {"Pendulum-v1": (1, 2048), "CartPole-v1": (8, 32)}


def linear(initial: float):
    """rl-zoo's `lin_<initial>`: `initial` times SB3's progress remaining (1 -> 0)."""
    return lambda progress_remaining: progress_remaining * initial


def hyperparams(env_id: str) -> dict:
    """SBX `PPO` keyword arguments (besides env, n_steps, seed) for `env_id`."""
    if env_id == "CartPole-v1":  # rl-zoo hyperparams/ppo.yml, tuned
        return {
            "batch_size": 256,
            "n_epochs": 20,
            "learning_rate": linear(1e-3),
            "gamma": 0.98,
            "gae_lambda": 0.8,
            "clip_range": linear(0.2),
            "ent_coef": 0.0,
        }
    import flax.linen as nn

    return {  # the article's
        "batch_size": 64,
        "n_epochs": 10,
        "learning_rate": 3e-4,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.01,
        "vf_coef": 0.5,
        "max_grad_norm": 0.5,
        "policy_kwargs": {"net_arch": [64, 64], "activation_fn": nn.tanh},
    }


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=ENVS, default="Pendulum-v1")
    parser.add_argument("--num-envs", type=int, default=None, help="default: the env's layout")
    parser.add_argument("--num-steps", type=int, default=None, help="default: the env's layout")
    parser.add_argument("--total-steps", type=int, default=1_048_576)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval", action="store_true")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    args = build_parser().parse_args(argv)
    num_envs, num_steps = LAYOUTS[args.env]
    args.num_envs = num_envs if args.num_envs is None else args.num_envs
    args.num_steps = num_steps if args.num_steps is None else args.num_steps
    return args


def main(argv=None):
    args = parse_args(argv)
    import gymnasium as gym
    import numpy as np
    import torch
    from sbx import PPO
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_num_threads(1)

    start = time.perf_counter()
    env = make_vec_env(args.env, n_envs=args.num_envs, seed=args.seed)
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=args.num_steps,
        **hyperparams(args.env),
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
    if args.env != "Pendulum-v1":
        out["env"] = args.env
    if args.eval:
        eval_start = time.perf_counter()
        eval_env = gym.make(args.env)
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
        out["eval_s"] = time.perf_counter() - eval_start
    print(json.dumps(out))


if __name__ == "__main__":
    main()

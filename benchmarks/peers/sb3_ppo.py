"""Stable-Baselines3 PPO, as a benchmark peer: the article's hyperparameters on Pendulum-v1
(the default), rl-zoo's tuned ones on CartPole-v1 (`--env CartPole-v1`).

Pendulum-v1: SB3's own defaults are kept where the article is silent: separate 64-64 tanh actor
and critic networks (SB3 has no shared-torso option for PPO any more), orthogonal init, Adam
eps 1e-5, and bootstrapping from the final observation at time limits.

CartPole-v1: rl-zoo's tuned entry (DLR-RM/rl-baselines3-zoo, `hyperparams/ppo.yml`,
`CartPole-v1:`): n_envs 8, policy MlpPolicy, n_steps 32, batch_size 256, gae_lambda 0.8,
gamma 0.98, n_epochs 20, ent_coef 0.0, learning_rate lin_1e-3, clip_range lin_0.2 (rl-zoo's
`lin_X`: X times the progress remaining, from X to 0 over the run); everything else is SB3's
default (vf_coef 0.5, max_grad_norm 0.5, separate 64-64 tanh actor and critic). rl-zoo trains
it for 1e5 steps; `--total-steps` sets the run's length (the bench gives jaxppo's).

One CPU thread. `--eval`: 100 deterministic gymnasium episodes (reset seeds 0..99).

    python sb3_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576 [--eval]
    python sb3_ppo.py --env CartPole-v1 --total-steps 200000 --eval
"""

from __future__ import annotations

import sb3_family  # beside this script (its folder is on sys.path when it runs)


def hyperparams(env_id: str) -> dict:
    """`PPO` keyword arguments (besides env, n_steps, seed) for `env_id`."""
    tanh = None
    if env_id == "Pendulum-v1":
        import torch

        tanh = torch.nn.Tanh
    return sb3_family.hyperparams(env_id, tanh)


def parse_args(argv=None):
    return sb3_family.parse_args(__doc__.splitlines()[0], argv)


def main(argv=None):
    args = parse_args(argv)
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)

    def make_model(env, n_steps):
        return PPO(
            "MlpPolicy",
            env,
            n_steps=n_steps,
            **hyperparams(args.env),
            seed=args.seed,
            device="cpu",
            verbose=0,
        )

    sb3_family.run(args, "Stable-Baselines3 PPO (1 thread)", make_model)


if __name__ == "__main__":
    main()

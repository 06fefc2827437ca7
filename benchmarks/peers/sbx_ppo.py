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
The run itself is `sb3_family.run`, shared with `sb3_ppo.py`.
`--eval`: 100 deterministic gymnasium episodes (reset seeds 0..99).

    python sbx_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576 [--eval]
    python sbx_ppo.py --env CartPole-v1 --total-steps 200000 --eval
"""

from __future__ import annotations

import sb3_family  # beside this script (its folder is on sys.path when it runs)


def hyperparams(env_id: str) -> dict:
    """`PPO` keyword arguments (besides env, n_steps, seed) for `env_id`."""
    tanh = None
    if env_id == "Pendulum-v1":
        import flax.linen as nn

        tanh = nn.tanh
    return sb3_family.hyperparams(env_id, tanh)


def parse_args(argv=None):
    return sb3_family.parse_args(__doc__.splitlines()[0], argv)


def main(argv=None):
    args = parse_args(argv)
    import torch
    from sbx import PPO

    torch.set_num_threads(1)

    def make_model(env, n_steps):
        return PPO(
            "MlpPolicy",
            env,
            n_steps=n_steps,
            **hyperparams(args.env),
            seed=args.seed,
            verbose=0,
        )

    sb3_family.run(args, "SBX PPO", make_model)


if __name__ == "__main__":
    main()

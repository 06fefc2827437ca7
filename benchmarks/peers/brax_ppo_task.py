"""brax's PPO trainer (`brax.training.agents.ppo.train`) on one of brax's own envs, as a peer.

The counterpart of `jaxppo train --preset brax-inverted-pendulum --env brax:<name>`: the same
env and physics pipeline (`--backend`: the jaxppo row's; brax's own default without it), the same
1000-step episodes and env steps, and the preset's hyperparameters mapped onto brax's layout:
64 envs step 64-step unrolls, so each update collects 4,096 steps (batch_size 8 unrolls x 8
minibatches of 512 samples), 4 epochs (num_updates_per_batch), lr 1e-3, discount 0.99, GAE
lambda 0.9, clip 0.2, no entropy bonus, gradient norm clipped to 0.5, rewards scaled by 0.1,
observations normalised, separate 64-64 tanh actor and critic. What stays brax's: a constant
learning rate (no linear anneal), a tanh-squashed Gaussian, its auto-reset to the episode's
cached first state, and timeouts bootstrapped only where the env reports `time_out`.

brax 0.14.2's trainer needs jax < 0.10 (`setup.sh brax` builds its venv). Prints one JSON
line: steps, train seconds (trainer call, compile included), compile seconds (the first
epoch's excess over the steady rate), steady SPS (the later epochs), final return (brax's
deterministic evaluation of `--eval-envs` whole episodes).

    python brax_ppo_task.py --env inverted_pendulum --total-steps 2000000
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import time

import jax

with contextlib.redirect_stdout(io.StringIO()):  # mjx's "Failed to import warp" lines
    from brax import envs as brax_envs
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

NUM_ENVS, UNROLL, BATCH, MINIBATCHES = 64, 64, 8, 8  # 4,096 env steps per update


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--env", default="inverted_pendulum", help="brax env name")
    parser.add_argument("--backend", default=None, help="physics pipeline (default: brax's)")
    parser.add_argument("--total-steps", type=int, default=2_000_000)
    parser.add_argument("--episode-length", type=int, default=1000)
    parser.add_argument("--evals", type=int, default=5, help="evaluations (epochs + 1), >= 3")
    parser.add_argument("--eval-envs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.evals < 3:
        parser.error("--evals must be at least 3 (the first epoch compiles)")

    kwargs = {"backend": args.backend} if args.backend else {}
    env = brax_envs.get_environment(args.env, **kwargs)
    reports_time_out = "time_out" in jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info
    network = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(64, 64),
        value_hidden_layer_sizes=(64, 64),
        activation=jax.nn.tanh,
    )
    epochs = []  # (steps done, training wall s so far) after each epoch

    def progress(step, metrics):
        if "training/walltime" in metrics:
            epochs.append((int(step), float(metrics["training/walltime"])))
        progress.last = metrics

    start = time.perf_counter()
    ppo.train(
        environment=env,
        num_timesteps=args.total_steps,
        episode_length=args.episode_length,
        num_envs=NUM_ENVS,
        unroll_length=UNROLL,
        batch_size=BATCH,
        num_minibatches=MINIBATCHES,
        num_updates_per_batch=4,
        learning_rate=1e-3,
        entropy_cost=0.0,
        discounting=0.99,
        gae_lambda=0.9,
        clipping_epsilon=0.2,
        max_grad_norm=0.5,
        vf_loss_coefficient=0.5,
        reward_scaling=0.1,
        normalize_observations=True,
        bootstrap_on_timeout=reports_time_out,
        network_factory=network,
        num_evals=args.evals,
        num_eval_envs=args.eval_envs,
        deterministic_eval=True,
        seed=args.seed,
        progress_fn=progress,
    )
    train_s = time.perf_counter() - start
    (first_steps, first_s), (last_steps, last_s) = epochs[0], epochs[-1]
    steady_sps = (last_steps - first_steps) / (last_s - first_s)
    print(
        json.dumps(
            {
                "system": "brax PPO",
                "env": f"brax:{args.env}",
                "backend": env.backend,
                "layout": f"{NUM_ENVS} env x {UNROLL}",
                "steps": last_steps,
                "train_s": train_s,
                "compile_s": max(first_s - first_steps / steady_sps, 0.0),
                "steady_sps": steady_sps,
                "final_return": float(progress.last["eval/episode_reward"]),
            }
        )
    )


if __name__ == "__main__":
    main()

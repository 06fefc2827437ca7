"""brax's PPO trainer (`brax.training.agents.ppo.train`) on jaxppo's Pendulum, as a peer.

The env is `jaxppo.envs.to_brax(Pendulum)`; brax's own wrappers add the 200-step limit and
auto-reset (to the episode's cached first state, brax's convention); brax masks the
truncated steps out of its GAE rather than bootstrapping them (its default). The article's
workload is mapped onto brax's layout: each update collects 2048 steps as 64-step unrolls,
minibatches are one 64-step unroll (64 samples), 10 epochs. brax keeps its own policy head
(tanh-squashed Gaussian) and separate 64-64 tanh actor and critic MLPs.

    python brax_ppo.py --num-envs 1 --total-steps 1048576
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import jax
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo

from jaxppo import envs


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument("--total-steps", type=int, default=1_048_576)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    env = envs.to_brax(envs.make("Pendulum-v1"))
    network = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(64, 64),
        value_hidden_layer_sizes=(64, 64),
        activation=jax.nn.tanh,
    )
    times, metrics_seen = [], []

    def progress(step, metrics):
        times.append(time.perf_counter())
        metrics_seen.append({k: float(v) for k, v in metrics.items()})

    start = time.perf_counter()
    ppo.train(
        environment=env,
        num_timesteps=args.total_steps,
        episode_length=200,
        num_envs=args.num_envs,
        unroll_length=64,
        batch_size=1,
        num_minibatches=32,
        num_updates_per_batch=10,
        learning_rate=3e-4,
        entropy_cost=0.01,
        discounting=0.99,
        gae_lambda=0.95,
        clipping_epsilon=0.2,
        max_grad_norm=0.5,
        vf_loss_coefficient=0.5,
        normalize_observations=False,
        network_factory=network,
        num_evals=2,
        num_eval_envs=16,
        seed=args.seed,
        progress_fn=progress,
    )
    total_s = time.perf_counter() - start
    final = metrics_seen[-1]
    sps = final.get("training/sps")
    steps = args.total_steps
    print(
        json.dumps(
            {
                "system": "brax PPO",
                "layout": f"{args.num_envs} env x {2048 // args.num_envs}",
                "steps": steps,
                "compile_s": None,
                "train_s": total_s,
                "steady_sps": sps if sps else steps / total_s,
                "final_eval_return": final.get("eval/episode_reward"),
            }
        )
    )


if __name__ == "__main__":
    main()

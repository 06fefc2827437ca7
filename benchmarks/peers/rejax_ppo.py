"""rejax PPO on a gymnax env (Pendulum-v1 by default, CartPole-v1, bsuite's Catch, misc's
FourRooms or MinAtar's Breakout), as a benchmark peer.

Pendulum-v1 (the default) uses the article's hyperparameters, the flags' defaults. For
CartPole-v1, `jaxppo bench` passes jaxppo's `cartpole` preset as flags
(`jaxppo.harness.peers.rejax_flags`): num_envs, num_steps, minibatch size (rejax takes the
number of minibatches: batch / minibatch size), epochs, learning rate (with `--anneal-lr`:
`optax.linear_schedule` to 0 over every gradient step, as jaxppo's `anneal_lr`), gamma,
gae_lambda, clip, ent_coef, vf_coef, max_grad_norm, hidden sizes and activation (tanh).

rejax's own choices stay as they are and are reported: separate actor and critic MLPs (jaxppo's
presets share the torso; rejax 0.1.3 has no convolutional torso, so MinAtar's grids reach its
MLPs flattened), each with its own Adam (optax's eps 1e-8; jaxppo's is 1e-5);
`max_grad_norm` applied element-wise (`optax.clip`), not to the global norm; a clipped value
loss (by `clip_eps`); no bootstrapping at time limits (gymnax 0.0.9's `done` ends the
episode either way) and no reward scaling. Its periodic evaluation (stochastic actions, 128
gymnax episodes) is reduced to one at the end of training (`eval_freq = total steps`).

`--eval` adds what the other peers report: 100 deterministic gymnasium episodes (seeds
0..99; the mode of the policy's distribution, clipped to the action bounds) of the trained
policy (the first seed's, with `--num-seeds`), as `eval_mean` and `eval_std`, and their
seconds as `eval_s`.

`--num-seeds N` trains N seeds (keys `seed`, `seed + 1`, ...) as one program: `algo.train`
vmapped over the keys, compiled once. `steady_sps` is then all seeds' steps together
(steps x seeds / train seconds).

    python rejax_ppo.py --num-envs 1 --num-steps 2048 --total-steps 1048576 [--num-seeds 16]
    python rejax_ppo.py --env CartPole-v1 --num-envs 16 --num-steps 128 --minibatch-size 512 \
        --num-epochs 4 --lr 2.5e-3 --anneal-lr --total-steps 200000 --eval
"""

from __future__ import annotations

import argparse
import json
import time

ENVS = ("Pendulum-v1", "CartPole-v1", "Catch-bsuite", "FourRooms-misc", "Breakout-MinAtar")
TWINNED = ("Pendulum-v1", "CartPole-v1")  # what `--eval` can play in gymnasium


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=ENVS, default="Pendulum-v1")
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument("--num-steps", type=int, default=2048)
    parser.add_argument("--total-steps", type=int, default=1_048_576)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-seeds", type=int, default=1)
    parser.add_argument("--minibatch-size", type=int, default=64)
    parser.add_argument("--num-epochs", type=int, default=10)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--anneal-lr", action="store_true", help="decay lr linearly to 0")
    parser.add_argument("--gamma", type=float, default=0.99)
    parser.add_argument("--gae-lambda", type=float, default=0.95)
    parser.add_argument("--clip-eps", type=float, default=0.2)
    parser.add_argument("--ent-coef", type=float, default=0.01)
    parser.add_argument("--vf-coef", type=float, default=0.5)
    parser.add_argument("--max-grad-norm", type=float, default=0.5)
    parser.add_argument("--hidden-sizes", default="64,64", help="e.g. 64,64")
    parser.add_argument("--activation", default="tanh", help="a flax.linen activation's name")
    parser.add_argument("--normalize-obs", action="store_true")
    parser.add_argument("--eval", action="store_true", help="100 gymnasium episodes at the end")
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.num_seeds < 1:
        parser.error("--num-seeds must be at least 1")
    if args.eval and args.env not in TWINNED:
        parser.error(f"--eval plays gymnasium's env, and gymnasium has no {args.env}")
    batch = args.num_envs * args.num_steps
    if args.minibatch_size < 1 or batch % args.minibatch_size:
        parser.error(f"--minibatch-size must divide num_envs x num_steps = {batch}")
    try:
        args.hidden_sizes = tuple(int(h) for h in args.hidden_sizes.split(","))
    except ValueError:
        parser.error(f"--hidden-sizes must be integers separated by commas: {args.hidden_sizes}")
    return args


def gymnasium_eval(algo, actor_params, env_id: str, episodes: int = 100) -> tuple[float, float]:
    """Mean and std of `episodes` deterministic gymnasium episodes (reset seeds 0, 1, ...)."""
    import gymnasium as gym
    import jax
    import jax.numpy as jnp
    import numpy as np

    discrete = algo.discrete
    space = algo.env.action_space(algo.env_params)

    def greedy(module, obs):
        mode = module._action_dist(obs).mode()
        return mode if discrete else jnp.clip(mode, space.low, space.high)

    act = jax.jit(lambda obs: algo.actor.apply(actor_params, obs[None], method=greedy)[0])
    env = gym.make(env_id)
    totals = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        total, done = 0.0, False
        while not done:
            action = np.asarray(act(jnp.asarray(obs, jnp.float32)))
            obs, reward, term, trunc, _ = env.step(int(action) if discrete else action)
            total += float(reward)
            done = term or trunc
        totals.append(total)
    env.close()
    return float(np.mean(totals)), float(np.std(totals))


def main(argv=None):
    args = parse_args(argv)
    import jax
    import numpy as np
    import optax
    from rejax import PPO

    batch = args.num_envs * args.num_steps
    num_minibatches = batch // args.minibatch_size
    updates = -(-args.total_steps // batch)  # rejax runs whole updates, rounding up
    lr = args.lr
    if args.anneal_lr:
        lr = optax.linear_schedule(args.lr, 0.0, updates * args.num_epochs * num_minibatches)
    algo = PPO.create(
        env=args.env,
        num_envs=args.num_envs,
        num_steps=args.num_steps,
        num_minibatches=num_minibatches,
        num_epochs=args.num_epochs,
        learning_rate=lr,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_eps=args.clip_eps,
        ent_coef=args.ent_coef,
        vf_coef=args.vf_coef,
        max_grad_norm=args.max_grad_norm,
        normalize_observations=args.normalize_obs,
        total_timesteps=args.total_steps,
        eval_freq=args.total_steps,
        skip_initial_evaluation=True,
        agent_kwargs={"activation": args.activation, "hidden_layer_sizes": args.hidden_sizes},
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
    steps = updates * batch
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
    if args.env != "Pendulum-v1":
        row["env"] = args.env
    if args.num_seeds > 1:
        row["final_eval_returns"] = [float(r) for r in returns[:, -1].mean(axis=-1)]
    if args.eval:
        actor_params = train_state.actor_ts.params
        if args.num_seeds > 1:
            actor_params = jax.tree.map(lambda x: x[0], actor_params)
        eval_start = time.perf_counter()
        row["eval_mean"], row["eval_std"] = gymnasium_eval(algo, actor_params, args.env)
        row["eval_s"] = time.perf_counter() - eval_start
    print(json.dumps(row))


if __name__ == "__main__":
    main()

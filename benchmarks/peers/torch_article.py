"""The article's PyTorch PPO, re-implemented from its description, as a benchmark peer.

Same algorithm and loop structure as the article: one `gymnasium` Pendulum-v1, a Python step
loop with one forward pass per step, a rollout buffer written one sample at a time, GAE that
treats time limits as terminations, then 10 epochs of 64-sample minibatches (clipped
surrogate, 0.5·MSE value loss weighted 0.5, entropy 0.01, global-norm clip 0.5, Adam 3e-4
eps 1e-5). One CPU thread. Prints one JSON line with the timings (and, with --eval, the
deterministic gymnasium return over 100 episodes; with --eval-episodes N, over N episodes
as `final_eval_return`, episode i reset with seed i).

    python torch_article.py --total-steps 1048576 [--seed 0] [--eval | --eval-episodes 100]
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn


def orthogonal(layer: nn.Linear, gain: float) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class ActorCritic(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 64):
        super().__init__()
        self.torso = nn.Sequential(
            orthogonal(nn.Linear(obs_dim, hidden), np.sqrt(2)),
            nn.Tanh(),
            orthogonal(nn.Linear(hidden, hidden), np.sqrt(2)),
            nn.Tanh(),
        )
        self.mean = orthogonal(nn.Linear(hidden, act_dim), 0.01)
        self.log_std = nn.Parameter(torch.zeros(1, act_dim))
        self.value = orthogonal(nn.Linear(hidden, 1), 1.0)

    def value_of(self, obs):
        return self.value(self.torso(obs)).reshape(-1)

    def evaluate(self, obs, action=None):
        features = self.torso(obs)
        dist = torch.distributions.Normal(self.mean(features), self.log_std.exp())
        if action is None:
            action = dist.sample()
        value = self.value(features).reshape(-1)
        return action, dist.log_prob(action).sum(1), dist.entropy().sum(1), value


class Buffer:
    """Fixed-size rollout storage, filled one transition at a time."""

    def __init__(self, size: int, obs_dim: int, act_dim: int):
        self.obs = torch.zeros(size, obs_dim)
        self.actions = torch.zeros(size, act_dim)
        self.log_probs = torch.zeros(size)
        self.rewards = torch.zeros(size)
        self.values = torch.zeros(size)
        self.dones = torch.zeros(size)
        self.advantages = torch.zeros(size)
        self.returns = torch.zeros(size)
        self.size, self.ptr = size, 0

    def add(self, obs, action, log_prob, reward, value, done):
        i = self.ptr
        self.obs[i], self.actions[i], self.log_probs[i] = obs, action, log_prob
        self.rewards[i], self.values[i], self.dones[i] = reward, value, done
        self.ptr += 1

    def finish(self, last_value, gamma, lam):
        next_adv = 0.0
        for t in reversed(range(self.size)):
            next_v = last_value if t == self.size - 1 else self.values[t + 1]
            not_done = 1.0 - self.dones[t]
            delta = self.rewards[t] + gamma * next_v * not_done - self.values[t]
            next_adv = delta + gamma * lam * not_done * next_adv
            self.advantages[t] = next_adv
        self.returns = self.advantages + self.values
        self.ptr = 0

    def minibatches(self, size):
        order = torch.randperm(self.size)
        for start in range(0, self.size, size):
            idx = order[start : start + size]
            yield (
                self.obs[idx],
                self.actions[idx],
                self.log_probs[idx],
                self.returns[idx],
                self.advantages[idx],
            )


def train(
    total_steps: int,
    seed: int,
    num_steps=2048,
    minibatch=64,
    epochs=10,
    lr=3e-4,
    gamma=0.99,
    lam=0.95,
    clip=0.2,
    ent=0.01,
    vf=0.5,
    max_norm=0.5,
):
    torch.manual_seed(seed)
    env = gym.make("Pendulum-v1")
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = ActorCritic(obs_dim, act_dim)
    opt = torch.optim.Adam(agent.parameters(), lr=lr, eps=1e-5)
    buf = Buffer(num_steps, obs_dim, act_dim)
    obs, _ = env.reset(seed=seed)
    returns, running, curve = [], 0.0, []
    for update in range(total_steps // num_steps):
        ended_before = len(returns)
        for _ in range(num_steps):
            obs_t = torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1)
            with torch.no_grad():
                action, log_prob, _, value = agent.evaluate(obs_t)
            act = np.clip(action.numpy(), -2.0, 2.0).flatten()
            obs, reward, terminated, truncated, _ = env.step(act)
            done = terminated or truncated
            running += float(reward)
            buf.add(obs_t, action, log_prob, float(reward), value, float(done))
            if done:
                obs, _ = env.reset()
                returns.append(running)
                running = 0.0
        if len(returns) > ended_before:
            curve.append(((update + 1) * num_steps, float(np.mean(returns[ended_before:]))))
        with torch.no_grad():
            last = agent.value_of(torch.as_tensor(obs, dtype=torch.float32).reshape(1, -1))
        buf.finish(last, gamma, lam)
        for _ in range(epochs):
            for b_obs, b_act, b_logp, b_ret, b_adv in buf.minibatches(minibatch):
                _, logp, entropy, value = agent.evaluate(b_obs, b_act)
                ratio = (logp - b_logp).exp()
                adv = (b_adv - b_adv.mean()) / (b_adv.std() + 1e-8)
                pg = torch.max(-adv * ratio, -adv * ratio.clamp(1 - clip, 1 + clip)).mean()
                v_loss = 0.5 * ((value - b_ret) ** 2).mean()
                loss = pg + vf * v_loss - ent * entropy.mean()
                opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), max_norm)
                opt.step()
    return agent, returns, curve


def evaluate(agent, episodes=100):
    env = gym.make("Pendulum-v1")
    totals = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        total, done = 0.0, False
        while not done:
            with torch.no_grad():
                mean = agent.mean(agent.torso(torch.as_tensor(obs, dtype=torch.float32)[None]))
            obs, r, term, trunc, _ = env.step(np.clip(mean.numpy()[0], -2.0, 2.0))
            total += float(r)
            done = term or trunc
        totals.append(total)
    return float(np.mean(totals)), float(np.std(totals))


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--total-steps", type=int, default=1_048_576)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--eval", action="store_true")
    parser.add_argument(
        "--eval-episodes",
        type=int,
        default=0,
        metavar="N",
        help="evaluate the final policy deterministically for N gymnasium episodes "
        "(resets seeded 0..N-1) and report their mean as final_eval_return",
    )
    parser.add_argument("--curve", help="write env_steps,episode_return per update to this CSV")
    args = parser.parse_args()
    if args.eval_episodes < 0:
        parser.error("--eval-episodes must be at least 0")
    torch.set_num_threads(1)
    start = time.perf_counter()
    agent, returns, curve = train(args.total_steps, args.seed)
    train_s = time.perf_counter() - start
    steps = (args.total_steps // 2048) * 2048
    out = {
        "system": "article PyTorch (1 thread)",
        "layout": "1 env x 2048",
        "steps": steps,
        "compile_s": 0.0,
        "train_s": train_s,
        "steady_sps": steps / train_s,
        "final_train_return": float(np.mean(returns[-10:])) if returns else None,
    }
    if args.eval:
        out["eval_mean"], out["eval_std"] = evaluate(agent)
    if args.eval_episodes:
        mean, std = evaluate(agent, args.eval_episodes)
        out.update(final_eval_return=mean, final_eval_std=std, eval_episodes=args.eval_episodes)
    if args.curve:
        with open(args.curve, "w") as f:
            f.write("env_steps,episode_return\n")
            f.writelines(f"{steps},{ret}\n" for steps, ret in curve)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

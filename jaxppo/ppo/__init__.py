"""PPO as pure functions: distributions, networks, acting, GAE, losses, rollout, update, seeds."""

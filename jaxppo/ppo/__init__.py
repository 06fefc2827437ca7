"""PPO itself, as pure functions: networks, acting, normalisation, GAE, losses, rollout, update."""

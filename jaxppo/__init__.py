"""jaxppo: PPO for continuous control in pure JAX, fast on a CPU."""

from jaxppo import envs
from jaxppo._version import __version__

__all__ = ["__version__", "envs"]

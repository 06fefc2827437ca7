"""What `jaxppo check`'s full mode adds from the harness, for Pendulum-v1 (the article's env):
the article reference's two sections and the article trainer's learning curve beside
learning parity's. It is a `jaxppo.check.suite.Addendum`; the check itself knows nothing of
the article or its PyTorch trainer.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
from pathlib import Path

import numpy as np

from jaxppo.check.parity import DEFAULT_ENV_ID, Section
from jaxppo.harness import article, peers

CURVE_LABEL = "article PyTorch trainer (1 seed)"
CURVE_STEPS = 1_048_576  # the article preset's budget in whole 2048-step updates


def torch_curve(steps: int, peers_dir: Path | None) -> tuple[np.ndarray, np.ndarray] | None:
    """One seed of the article's trainer: `(env_steps, returns)` per finished episode, or
    None without the torch peer venv."""
    python = peers.peer_python(peers_dir, article.TORCH.name) if peers_dir else None
    if python is None or not python.is_file():
        return None
    out = Path(os.environ.get("TMPDIR", "/tmp")) / f"jaxppo-torch-curve-{os.getpid()}.csv"
    script = peers_dir / article.TORCH.script
    command = [str(python), str(script), "--total-steps", str(steps), "--curve", str(out)]
    subprocess.run(command, check=True, capture_output=True)
    data = np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)
    return data[:, 0], data[:, 1]


@dataclasses.dataclass(frozen=True)
class ArticleAddendum:
    """The article reference, for the default Pendulum-v1 (other envs and systems: nothing).

    `peers_dir` defaults to `peers.find_peers_dir()`."""

    plan: article.ArticlePlan = article.ArticlePlan()
    peers_dir: Path | None = None

    def _covers(self, env_id: str) -> bool:
        return env_id == DEFAULT_ENV_ID

    def _peers(self) -> Path | None:
        return self.peers_dir if self.peers_dir is not None else peers.find_peers_dir()

    def curves(self, env_id: str, env_kwargs) -> dict[str, list]:
        if not self._covers(env_id) or env_kwargs:
            return {}
        curve = torch_curve(CURVE_STEPS, self._peers())
        return {} if curve is None else {CURVE_LABEL: [curve]}

    def sections(self, out: Path, env_id: str, env_kwargs) -> list[Section]:
        if not self._covers(env_id):
            return []
        return article.sections(self.plan, out, self._peers(), env_kwargs=env_kwargs)

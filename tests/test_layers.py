"""The package's layers: every module imports only its own layer and those below it.

Lazy imports inside functions count too: a function-level import of a higher layer is the
same dependency, only hidden.
"""

import ast
from pathlib import Path

import jaxppo

ROOT = Path(jaxppo.__file__).parent
# Bottom to top; one rank per layer (modules of the same rank may import each other).
RANKS = {
    "_version": 0,
    "system": 0,
    "envs": 1,
    "config": 2,
    "ppo": 3,
    "reference": 4,
    "runs": 5,
    "check": 6,
    "bench": 6,
    "cli": 7,
    "__main__": 8,
    "__init__": 8,
}


def _layer(module: str) -> str:
    """`jaxppo.runs.trainer` -> `runs`; `jaxppo` itself -> `__init__`."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith("jaxppo")]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("jaxppo"):
            if node.module == "jaxppo":  # `from jaxppo import envs`
                found += [f"jaxppo.{a.name}" for a in node.names]
            else:
                found.append(node.module)
    return found


def test_no_import_runs_upward():
    upward = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        own = rel.parts[0]
        for module in _imports(path):
            target = _layer(module)
            if target in RANKS and RANKS[target] > RANKS[own]:
                upward.append(f"{'/'.join(rel.parts)} imports {module}")
    assert not upward, "imports that run upward:\n" + "\n".join(upward)


def test_every_package_has_a_layer():
    layers = {p.relative_to(ROOT).with_suffix("").parts[0] for p in ROOT.rglob("*.py")}
    assert layers <= set(RANKS), sorted(layers - set(RANKS))

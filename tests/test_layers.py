"""The package's layers: every module imports only its own layer and those below it, and no
two modules import each other, directly or through others.

Lazy imports inside functions count too: a function-level import of a higher layer (or one
that closes a cycle) is the same dependency, only hidden.
"""

import ast
from pathlib import Path

import jaxppo

ROOT = Path(jaxppo.__file__).parent
# Bottom to top; one rank per layer (modules of the same rank may import each other).
RANKS = {
    "_version": 0,
    "errors": 0,
    "system": 0,
    "envs": 1,
    "config": 2,
    "backend_traits": 2,
    "config_files": 2,
    "presets": 2,
    "ppo": 3,
    "reference": 4,
    "store": 5,
    "analysis": 6,
    "training": 7,
    "check": 8,
    "harness": 9,
    "cli": 10,
    "__main__": 11,
    "__init__": 11,
}
# The harness (peers' rows, the article reference) sits beside the trainer: only the commands
# that run it (`jaxppo bench`, `jaxppo check`'s full mode) import it.
HARNESS_IMPORTED_BY = {"harness", "cli"}


def _layer(module: str) -> str:
    """`jaxppo.training.trainer` -> `training`; `jaxppo` itself -> `__init__`."""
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


def test_nothing_of_the_trainer_imports_the_harness():
    importers = sorted(
        "/".join(path.relative_to(ROOT).parts)
        for path in ROOT.rglob("*.py")
        if path.relative_to(ROOT).parts[0] not in HARNESS_IMPORTED_BY
        and any(_layer(module) == "harness" for module in _imports(path))
    )
    assert not importers, f"the trainer imports the harness: {importers}"


def test_every_package_has_a_layer():
    layers = {p.relative_to(ROOT).with_suffix("").parts[0] for p in ROOT.rglob("*.py")}
    assert layers <= set(RANKS), sorted(layers - set(RANKS))


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(("jaxppo", *parts))


def _targets(path: Path, modules: set[str]) -> set[str]:
    """The package's modules that `path` imports (`from a import b`: module `a.b` if there
    is one, else `a`)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [f"{node.module}.{a.name}" for a in node.names]
            names = [n if n in modules else node.module for n in names]
        else:
            continue
        found |= {n for n in names if n in modules}
    return found


def import_graph() -> dict[str, set[str]]:
    paths = sorted(ROOT.rglob("*.py"))
    modules = {_module_name(p) for p in paths}
    return {_module_name(p): _targets(p, modules) - {_module_name(p)} for p in paths}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path `[a, b, ..., a]`, or None (depth-first, three colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        path.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_no_import_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "an import cycle: " + " -> ".join(cycle)


def test_the_cycle_finder_finds_one():
    # The test above must be able to fail: a three-module cycle and a clean graph.
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_no_test_hooks_in_the_package():
    # Kill points for crash tests live in tests/kill_at.py; a variable left set in a shell
    # must never change what a user's run does.
    hooks = [
        str(p.relative_to(ROOT)) for p in ROOT.rglob("*.py") if "FAULT_INJECT" in p.read_text()
    ]
    assert not hooks, hooks


# Figures belong to results files, which name their machine; code that names a CPU or a
# results file goes stale when the figures are regenerated elsewhere.
_STALE_IN_CODE = ("EPYC", "Xeon", "Ryzen", "benchmarks/results/")
# The one place a results folder is named by design: where `jaxppo bench --out` is told to
# write the repository's own figures.
_RESULTS_FOLDER_NAMED = {"cli/parser.py", "harness/suite.py"}


def test_no_machine_or_results_file_is_named_in_the_package():
    named = [
        f"{p.relative_to(ROOT)}: {word}"
        for p in sorted(ROOT.rglob("*.py"))
        for word in _STALE_IN_CODE
        if word in p.read_text()
        and not (
            word == "benchmarks/results/" and str(p.relative_to(ROOT)) in _RESULTS_FOLDER_NAMED
        )
    ]
    assert not named, named


OPTIONAL_PACKAGES = {"brax", "gymnax", "mujoco", "pygame", "imageio"}


def test_public_names_are_not_shadowed_by_subpackages():
    # Importing a sub-package binds its name on `jaxppo`: none may share a public name
    # (a package `jaxppo/train/` once turned `jaxppo.train(...)` into a module).
    import importlib

    for path in sorted(ROOT.rglob("*.py")):
        if path.stem != "__main__":  # running it is the command itself
            try:
                importlib.import_module(_module_name(path))
            except ModuleNotFoundError as e:  # an extra's module (brax, gymnax) not installed
                if e.name not in OPTIONAL_PACKAGES:
                    raise
    shadowed = [n for n in jaxppo._EXPORTS if isinstance(getattr(jaxppo, n), type(jaxppo))]
    assert not shadowed, shadowed


MAX_MODULE_LINES = 400  # past this a module holds more than one job: split it


def test_no_module_is_over_400_lines():
    long = {
        str(path.relative_to(ROOT)): n
        for path in ROOT.rglob("*.py")
        if (n := len(path.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"split these modules: {long}"


MAX_FUNCTION_LINES = 60  # past this a function does several things: split it, or say why
LONG_BECAUSE = "One function, "  # how a docstring says why a function is longer


def _long_functions() -> dict[str, int]:
    """Functions whose code (after the docstring) is over `MAX_FUNCTION_LINES` lines and whose
    docstring does not say why, as `path:line name` -> lines."""
    long = {}
    for path in sorted(ROOT.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            doc = ast.get_docstring(node) or ""
            body = node.body[1:] if doc and len(node.body) > 1 else node.body
            lines = node.end_lineno - body[0].lineno + 1
            if lines > MAX_FUNCTION_LINES and LONG_BECAUSE not in doc:
                long[f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"] = lines
    return long


def test_no_function_is_over_60_lines_without_a_reason():
    long = _long_functions()
    assert not long, f"split these functions, or say in the docstring why not: {long}"

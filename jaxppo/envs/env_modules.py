"""Where the module of a `gym:MODULE:NAME` id may be imported from: the code a run runs.

A module the user names (on the command line, in a `--config` file, in Python) is imported
as Python would, with the working directory searched after the installed packages (the same
for `jaxppo` and `python -m jaxppo`, which no longer puts the working directory first).

A module a received folder names (its config.json or sweep.json, read by `eval`, `plot`,
`train --resume`, `sweep --resume`, `check --run`, `load_policy`) is imported from installed
packages only: never from the working directory or from the folder itself, where whoever
made the folder could have put it. Anything else is refused in one line, before the module
runs, unless the user trusts it: `--trust-env-module` on the command line, or the module's
name (or `*`) in `JAXPPO_TRUST_ENV_MODULES` (comma-separated), which the processes a command
starts inherit. A module the command line named is trusted for the rest of the command.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType
from typing import Any

from jaxppo.errors import first_line

PREFIX = "gym:"  # the ids `envs.gymnasium_env` makes
TRUST_VARIABLE = "JAXPPO_TRUST_ENV_MODULES"
EVERY_MODULE = "*"


def module_of(env_id: Any) -> str | None:
    """The module a `gym:` id imports (`gym:pkg.envs:Env` -> "pkg.envs"); None for any other
    id, and for a `gym:` id of gymnasium's registry alone (`gym:CartPole-v1`)."""
    if not (isinstance(env_id, str) and env_id.startswith(PREFIX)):
        return None
    module, sep, _ = env_id[len(PREFIX) :].partition(":")
    return module if sep else None


def trusted() -> set[str]:
    """The modules this process may import for a received folder (`*`: any)."""
    return {name for name in os.environ.get(TRUST_VARIABLE, "").split(",") if name}


def trust(module: str) -> None:
    """Trusts `module` (or `*`) for the rest of this process and the processes it starts."""
    os.environ[TRUST_VARIABLE] = ",".join(sorted(trusted() | {module}))


def trust_named(env_id: Any) -> None:
    """Trusts the module of an env id the user named (none for other ids)."""
    module = module_of(env_id)
    if module is not None:
        trust(module)


@contextlib.contextmanager
def _search_path(path: list[str]) -> Iterator[None]:
    saved = sys.path[:]
    sys.path[:] = path
    try:
        yield
    finally:
        sys.path[:] = saved


def import_named(module: str) -> ModuleType:
    """Imports a module the user named: installed packages first, then the working
    directory (ImportError as Python raises it)."""
    cwd = os.getcwd()
    if module in sys.modules or cwd in sys.path or "" in sys.path:
        return importlib.import_module(module)
    with _search_path([*sys.path, cwd]):
        return importlib.import_module(module)


def _entry_is_untrusted(entry: str, cwd: Path, folder: Path) -> bool:
    path = Path(entry or ".").resolve()
    return path == cwd or path == folder or folder in path.parents


def _root(spec) -> Path | None:
    """The folder a module was found in (the sys.path entry it came from)."""
    if spec.origin in (None, "built-in", "frozen") or not spec.has_location:
        return None
    origin = Path(spec.origin).resolve()
    return origin.parent.parent if origin.name == "__init__.py" else origin.parent


def admit_received(env_id: Any, folder: Path) -> None:
    """Imports the module that a received folder's env id names, from installed packages
    only, before anything else imports it; a one-line ValueError, naming the module and how
    to trust it, when it is not installed (it would come from the working directory or the
    folder) or is not an absolute module name. Trusted modules are left to `import_named`."""
    module = module_of(env_id)
    if module is None or EVERY_MODULE in trusted() or module in trusted():
        return
    how = "pass --trust-env-module (or set JAXPPO_TRUST_ENV_MODULES) if you trust its code"
    if not all(part.isidentifier() for part in module.split(".")):
        raise ValueError(
            f"env {env_id}: {module!r} is not an absolute module name; a received folder's "
            f"env module is imported from installed packages only ({how})"
        )
    cwd, where = Path.cwd().resolve(), Path(folder).resolve()
    path = [e for e in sys.path if not _entry_is_untrusted(e, cwd, where)]
    refused = ValueError(
        f"env {env_id}: module {module!r} is not an installed package, and a received "
        "folder's env module is imported from installed packages only, never from the "
        f"working directory or the folder ({how})"
    )
    top = module.split(".")[0]
    with _search_path(path):
        try:
            spec = importlib.util.find_spec(top)
        except (ImportError, ValueError):
            spec = None
        if spec is None:
            raise refused
        root = _root(spec)
        if root is not None and _entry_is_untrusted(str(root), cwd, where):
            raise refused  # imported earlier, from where a received folder must not import
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise ValueError(f"env {env_id}: cannot import {module!r} ({e})") from None
        except Exception as e:  # the installed module's own code failed: its error
            raise ValueError(
                f"env {env_id}: importing {module!r} raised {type(e).__name__}: {first_line(e)}"
            ) from None

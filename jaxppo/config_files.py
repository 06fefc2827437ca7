"""Config files: the flat TOML a user writes or `jaxppo config` prints, read and written.

`load_toml` gives field name -> value (plus an `[env_kwargs]` table) for
`config.apply_overrides`; `to_toml` writes every field under its help text.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from jaxppo.config import CONFIG_FIELDS, HPARAM_FIELDS, Config, HyperParams, to_dict
from jaxppo.errors import ConfigError

# A config file is a few lines; a larger file is a mistake (read whole, it would fill memory).
MAX_CONFIG_BYTES = 2**20


def load_toml(path: str | Path) -> dict[str, Any]:
    """Reads a flat TOML table of field names (plus an `[env_kwargs]` table of env parameters);
    raises `ConfigError` when unreadable."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except OSError as e:
        raise ConfigError(f"config file {str(path)!r} is not readable: {e.strerror or e}") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(
            f"config file {str(path)!r} is over {MAX_CONFIG_BYTES // 2**20} MiB: not a config"
        )
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"config file {str(path)!r} is not text (not UTF-8)") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {str(path)!r} is not readable TOML: {e}") from None
    except RecursionError:
        raise ConfigError(f"config file {str(path)!r} nests too deep to be a config") from None
    return {k.replace("-", "_"): v for k, v in data.items()}


def to_toml(
    config: Config, hparams: HyperParams, header: str = "", preset: str | None = None
) -> str:
    """The config file `load_toml` reads back to the same `config` and `hparams`: every field
    (each under its help as a comment), then the `[env_kwargs]` table; `header` lines go
    first, as comments. Every field is written, so the file needs no preset; `preset`, when
    given, is written first all the same, since it names the runs trained from the file."""
    data = to_dict(config, hparams)
    env_kwargs = data.pop("env_kwargs")
    lines = [f"# {line}" for line in header.splitlines()]
    if preset is not None:
        lines += ["# the preset the runs are named after (every field below overrides it)"]
        lines += [f"preset = {toml_value(preset)}"]
    fields = {**CONFIG_FIELDS, **HPARAM_FIELDS}
    for name, value in data.items():
        lines += [f"# {fields[name].metadata['help']}", f"{name} = {toml_value(value)}"]
    # Written even when empty: an absent table would leave the kwargs to the default preset.
    lines += ["", f"# {CONFIG_FIELDS['env_kwargs'].metadata['help']}", "[env_kwargs]"]
    lines += [f"{name} = {toml_value(value)}" for name, value in env_kwargs.items()]
    return "\n".join(lines) + "\n"


def toml_value(value: Any) -> str:
    if isinstance(value, bool):  # before int: a bool is an int
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # shortest text that reads back to the same float
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string (JSON's escapes are TOML's)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")

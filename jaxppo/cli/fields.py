"""The flags that set config and hyperparameter fields, one per field of `config.py` (its help
text, its type), shared by `train` and `sweep`.

Each flag's help ends with the value a run gets without it: the preset's (`--preset NAME
--help` shows that preset's, and a `--config FILE` on the same line is applied too), else the
default preset's. A few fields also answer to the names other PPO libraries give them
(`ALIASES`: `--learning-rate` is `--lr`).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from jaxppo.config import ALL_DEVICES, CONFIG_FIELDS, HPARAM_FIELDS, Config, HyperParams
from jaxppo.envs.kwargs import parse_env_kwargs
from jaxppo.errors import ConfigError
from jaxppo.presets import DEFAULT_PRESET, get_preset, resolve

# Other libraries' names for jaxppo's fields (CleanRL, Stable-Baselines3, rl-zoo), as flags.
ALIASES: dict[str, tuple[str, ...]] = {
    "lr": ("--learning-rate",),
    "total_steps": ("--total-timesteps",),
    "num_epochs": ("--update-epochs", "--n-epochs"),
    "clip_eps": ("--clip-coef", "--clip-range"),
}
# Fields a sweep sets once for every combination (its own --env, --env-kwargs) or not at all.
SWEEP_FIXED = ("env", "env_backend", "env_kwargs")


def _parse_bool(text: str) -> bool:
    lowered = text.strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def _parse_sizes(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(part) for part in text.split(","))  # "64,,64" is a typo, not 64,64
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None


def _parse_count_or_all(text: str) -> int:
    if text.strip().lower() == "all":
        return ALL_DEVICES
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number or all, got {text!r}") from None


def parse_env_kwargs_flag(text: str) -> tuple:
    try:
        return parse_env_kwargs(text)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


@functools.cache
def _field_types() -> dict[str, Any]:
    """Each field's type, resolved (config.py's annotations are strings)."""
    return {**typing.get_type_hints(Config), **typing.get_type_hints(HyperParams)}


def flag_type(field: dataclasses.Field):
    """`(parse, metavar)` of a field's flag."""
    kind = _field_types()[field.name]
    if field.metadata.get("kind") == "pairs":
        return parse_env_kwargs_flag, "NAME=VALUE,..."
    if field.metadata.get("kind") == "count_or_all":
        return _parse_count_or_all, "N|all"
    if kind is bool:
        return _parse_bool, "BOOL"
    if kind is int:
        return int, "N"
    if kind is float:
        return float, "X"
    if kind == tuple[int, ...]:
        return _parse_sizes, "N,N"
    return str, "NAME"


def option_strings(name: str) -> tuple[str, ...]:
    """A field's flag and its aliases: `lr` -> `("--lr", "--learning-rate")`."""
    return ("--" + name.replace("_", "-"), *ALIASES.get(name, ()))


class HelpDefaults(NamedTuple):
    """The values `--help` shows as each flag's default, and where they come from."""

    config: Config
    hparams: HyperParams
    source: str  # e.g. "preset cartpole", "preset fast, then run.toml"

    def value(self, name: str) -> str:
        """A field's value as its flag would take it: `64,64`, `true`, `g=9.81`."""
        value = getattr(self.config if name in CONFIG_FIELDS else self.hparams, name)
        if isinstance(value, bool):
            return "true" if value else "false"
        if name == "env_kwargs":
            return ",".join(f"{k}={v}" for k, v in value) or "none"
        if name == "devices" and value == ALL_DEVICES:
            return "all"
        if isinstance(value, tuple):
            return ",".join(str(v) for v in value)
        if name in HPARAM_FIELDS:
            return repr(float(value))
        return str(value)


def _value_after(argv: Sequence[str], flag: str) -> str | None:
    """The last value given to `flag` in `argv` (`--flag V` or `--flag=V`), else None."""
    found = None
    for i, token in enumerate(argv):
        if token == flag and i + 1 < len(argv):
            found = argv[i + 1]
        elif token.startswith(flag + "="):
            found = token.split("=", 1)[1]
    return found


def help_defaults(argv: Sequence[str]) -> HelpDefaults:
    """What a run of `argv` starts from before its field flags: its `--preset` and
    `--config` (the file only when `argv` asks for help, so no other command reads it
    twice), else the default preset. A preset or file that does not resolve falls back to
    the default preset: the parse that follows reports it in one line. When `argv` asks for
    help, the parse would print it instead, with defaults that are not the run's: the
    `ConfigError` is raised here."""
    preset = _value_after(argv, "--preset")
    config_file = _value_after(argv, "--config")
    wants_help = any(token in ("-h", "--help") for token in argv)
    if not wants_help:
        config_file = None
    named = preset or DEFAULT_PRESET
    try:
        config, hparams = resolve(preset, config_file, {})
    except ConfigError:
        if wants_help:
            raise
        start = get_preset(DEFAULT_PRESET)
        return HelpDefaults(start.config, start.hparams, f"preset {DEFAULT_PRESET}")
    if config_file is not None:
        # The file may name its own preset; say "preset" only when the flag chose it.
        source = f"preset {preset}, then {Path(config_file).name}" if preset else config_file
        return HelpDefaults(config, hparams, source)
    return HelpDefaults(config, hparams, f"preset {named}")


def _help(text: str) -> str:
    return text.replace("%", "%%")  # argparse formats help with %


class OneSpelling(argparse.Action):
    """A field's flag: stored like argparse's `store` (the same flag again: the last value
    wins, as on any command line), but refused when the field was set already by another
    spelling of it (`--lr` then its alias `--learning-rate`): two names for one field on
    one line read as two settings, and last-wins would drop one (a swept list) unsaid."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = namespace.__dict__.setdefault("_field_flags_given", {})
        first = given.setdefault(self.dest, option_string)
        if first != option_string:
            parser.error(f"{option_string} and {first} both set {self.dest}: give one of them")
        setattr(namespace, self.dest, values)


def add_train_field_flags(parser: argparse.ArgumentParser, defaults: HelpDefaults) -> None:
    """One flag per field, each defaulting to None (not given: the preset's or file's value
    stays), its help ending with `defaults`' value."""
    groups = (
        ("static config (recompiles)", CONFIG_FIELDS),
        ("hyperparameters (traced)", HPARAM_FIELDS),
    )
    for title, fields in groups:
        group = parser.add_argument_group(f"{title}; defaults from {defaults.source}")
        for name, field in fields.items():
            parse, metavar = flag_type(field)
            choices = field.metadata.get("choices")
            among = f"{'|'.join(choices)}; " if choices else ""
            # A switch reads as a bare flag too (`--data-parallel`: true).
            bare = {"nargs": "?", "const": True} if field.metadata.get("kind") == "switch" else {}
            group.add_argument(
                *option_strings(name),
                dest=name,
                action=OneSpelling,
                type=parse,
                metavar=metavar,
                default=None,
                **bare,
                help=_help(f"{field.metadata['help']} ({among}default {defaults.value(name)})"),
            )


# A sweep's static values are separated by commas, except hidden sizes, whose own commas
# separate layers: their alternatives are separated by slashes.
SWEEP_HELP = {
    "hidden_sizes": "hidden layer widths, alternatives separated by /, e.g. 64,64/128,128"
}


def add_sweep_field_flags(parser: argparse.ArgumentParser, defaults: HelpDefaults) -> None:
    """One flag per swept field, taking the values as text (`sweep.parse_hparam_values`
    and the static parsing read them); its help ends with the value used when not swept."""
    for title, fields in (
        ("hyperparameters (traced)", HPARAM_FIELDS),
        ("static config", CONFIG_FIELDS),
    ):
        group = parser.add_argument_group(f"{title}; defaults from {defaults.source}")
        for name, field in fields.items():
            if name in SWEEP_FIXED:
                continue
            group.add_argument(
                *option_strings(name),
                dest=name,
                action=OneSpelling,
                metavar="VALUES",
                help=_help(
                    f"{SWEEP_HELP.get(name, field.metadata['help'])} "
                    f"(default {defaults.value(name)})"
                ),
            )

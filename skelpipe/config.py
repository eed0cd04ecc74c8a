"""Stage configs are frozen pydantic models, and the CLI is generated from them.

A config field carries its command-line form in its metadata (:func:`option`): the help text
with its unit, the flag (default ``--field-name``), a short alias, whether it is a positional
argument, and the type the command line gives it (a string a validator parses, e.g. ``I/N``).
:mod:`skelpipe.commands` turns a config class into a typer command from that alone, so every
option is declared once. Every way of making a config (flags, YAML, Python) goes through the
same pydantic validation, and every problem is one line (:func:`one_line`): ``key: problem``.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from pathlib import Path
from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import BadConfig

#: help texts of options many commands share
WORKERS_HELP = "Episodes processed in parallel (processes; default: number of CPU cores)."
QUIET_HELP = "No progress bars (status lines are also suppressed)."

#: the command-line types a field may declare (``cli_type``), when its own type is not one typer reads
CLI_TYPES = {"str": str, "int": int, "float": float, "bool": bool, "path": Path, "paths": list[Path],
             "strs": list[str]}


def option(default: Any = ..., help: str = "", *, flag: str | None = None, short: str | None = None,
           argument: bool = False, cli_type: str | None = None, cli: bool = True, shared: tuple[str, ...] = (),
           **field: Any) -> Any:
    """A config field and its command-line form.

    help: what it is, with its unit (shown by ``--help`` and in the JSON schema). flag: the long
    option (default ``--<field-name>``). short: e.g. ``-o``. argument: a positional argument.
    cli_type: a key of :data:`CLI_TYPES`, the type the command line passes when the field's own
    type is not one typer reads (e.g. ``"str"`` for ``I/N``, which a validator parses). cli:
    False keeps the field out of the command line. shared: for a nested config, its fields that
    take the value of the outer config's field of the same name instead of an option of their own.
    """
    form = {"flag": flag, "short": short, "argument": argument, "cli": cli, "type": cli_type, "shared": list(shared)}
    return Field(default, description=help, json_schema_extra={"cli_form": form}, **field)


def cli_form(info: Any) -> dict[str, Any]:
    """The command-line form of a field (:func:`option`'s keywords; ``cli: False`` when it has none)."""
    return dict((info.json_schema_extra or {}).get("cli_form", {"cli": False}))


def one_of(value: Any, choices: Iterable[Any]) -> Any:
    """``value`` when it is one of ``choices``; else a ValueError ``one of a, b, got 'x'`` (for a
    field validator: the config names the field)."""
    choices = list(choices)
    if value not in choices:
        raise ValueError(f"one of {', '.join(map(str, choices))}, got {value!r}")
    return value


def not_empty(what: str) -> Any:
    """A field validator refusing an empty sequence: ``give at least one <what>``."""
    def check(cls: Any, value: Any) -> Any:
        if not value:
            raise ValueError(f"give at least one {what}")
        return value
    return check


class StageConfig(BaseModel):
    """Base of every stage config: frozen, unknown keys refused, every failure a BadConfig line.

    A config used as a field of another (``ExecutorOptions`` in a stage's config) is flattened
    into the command; ``config_flag`` names the option that reads it from YAML, ``config_help``
    what that file holds. ``cli_inputs``: options of the command line that are not fields
    themselves (each an :func:`option` with a ``cli_type``); a ``mode="before"`` validator of the
    config folds them into the fields they set (lift-human's ``--model`` into its estimator
    options), so each is still declared once."""

    model_config = ConfigDict(frozen=True, extra="forbid", arbitrary_types_allowed=True)
    cli_inputs: ClassVar[dict[str, Any]] = {}
    config_flag: ClassVar[str | None] = None
    config_name: ClassVar[str] = "config"
    config_help: ClassVar[str] = "config options"
    #: what the user is told after Ctrl-C (``skelpipe: interrupted; <this>``)
    on_interrupt: ClassVar[str] = "finished episodes are kept and a rerun resumes"

    def __init__(self, *args: Any, **values: Any) -> None:
        names = list(type(self).model_fields)
        if len(args) > len(names):
            raise TypeError(f"{type(self).__name__} takes at most {len(names)} positional values")
        values = dict(zip(names, args)) | values          # positional values in field order
        try:
            super().__init__(**values)
        except ValidationError as exc:
            raise BadConfig(None, one_line(exc, known=type(self).model_fields, dashes=True)) from None

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any):
        """The config from a YAML mapping of field names (``overrides`` win); errors name the file."""
        values = load_yaml_mapping(path, cls.model_fields, what=cls.config_name)
        try:
            return cls(**(values | overrides))
        except BadConfig as exc:
            raise BadConfig(path, exc.problem) from None

    def replace(self, **changes: Any):
        """A copy with ``changes``, validated again."""
        return type(self)(**(dict(self) | changes))


def load_yaml_mapping(path: str | Path, known: Iterable[str], what: str = "config") -> dict[str, Any]:
    """A YAML file's top-level mapping; BadConfig naming the file when it is unreadable, not a
    mapping, or has a key outside ``known`` (``what``: the kind of options, e.g. ``executor``)."""
    import yaml

    try:
        obj = yaml.safe_load(Path(path).read_text()) or {}
    except OSError as exc:
        raise BadConfig(path, f"{what} config unreadable ({exc.strerror or exc.__class__.__name__})") from None
    except yaml.YAMLError:
        raise BadConfig(path, f"{what} config is not valid YAML") from None
    if not isinstance(obj, dict):
        raise BadConfig(path, f"{what} config must be a mapping of option: value")
    known = sorted(known)
    unknown = sorted(map(str, set(obj) - set(known)))
    if unknown:
        close = difflib.get_close_matches(unknown[0], known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise BadConfig(path, f"unknown {what} option(s) {', '.join(unknown)}{hint}; known: {', '.join(known)}")
    return obj


def one_line(exc: ValidationError, most: int = 3, known: Iterable[str] = (), dashes: bool = False) -> str:
    """pydantic errors -> ``key.path: problem; ...`` on one line (the first ``most`` of them);
    an unknown key gets the closest of ``known`` as a hint. dashes: write ``fov_deg`` as the
    option name ``fov-deg``."""
    known = list(known)
    parts = []
    for err in exc.errors()[:most]:
        loc = ""
        for p in err["loc"]:
            if isinstance(p, int):
                loc += f"[{p}]"
            elif not str(p).startswith("function-"):
                loc += f".{p}" if loc else str(p)
        if err["type"] == "extra_forbidden":
            close = difflib.get_close_matches(str(err["loc"][-1]), known, n=1)
            msg = "unknown key" + (f" (did you mean {close[0]!r}?)" if close else "")
        elif err["type"] == "missing":
            msg = "missing required key"
        else:
            msg = err["msg"].removeprefix("Value error, ")
        name = loc.replace("_", "-") if dashes else loc
        parts.append(f"{name}: {msg}" if name else msg if err["type"] == "value_error" else f"(top level): {msg}")
    more = len(exc.errors()) - most
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def comma_names(value: Any) -> Any:
    """A field validator (``mode="before"``): ``"a,b"`` (the command line) as ``("a", "b")``;
    a list (YAML, Python) as a tuple."""
    if isinstance(value, str):
        return tuple(n.strip() for n in value.split(",") if n.strip())
    return value


__all__ = ["CLI_TYPES", "QUIET_HELP", "WORKERS_HELP", "comma_names", "StageConfig", "option", "cli_form", "one_line", "one_of", "not_empty", "load_yaml_mapping"]

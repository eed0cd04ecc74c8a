"""typer commands generated from stage configs (:mod:`skelpipe.config`): each option is declared
once, on its config field, with its help and unit.

:func:`config_command` reads a config class's fields (their :func:`~skelpipe.config.option`
metadata) and registers a command whose parameters are those fields: positional arguments,
options with their flags and short aliases, ``(default: ...)`` appended to the help. A field
whose type is another config (``ExecutorOptions``) is flattened: its own options join the
command, and its ``config_flag`` (``--executor-config``) reads it from YAML, flags winning. The
command builds the config through its one validation path and calls the stage, imported only then (:func:`entry_point`). Every command is
wrapped in :func:`user_errors` (a SkelpipeError or OSError as one line, exit code 2) and the app
uses :class:`OneLineUsageErrors` (click's usage errors as one line too).
"""

from __future__ import annotations

import functools
import importlib
import inspect
import sys
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
import typer.core

from .config import CLI_TYPES, StageConfig, cli_form, load_yaml_mapping
from .errors import BadConfig, SkelpipeError

# typer >= 0.29 vendors click as typer._click; older typer depends on click and uses it itself
_click_errors = (getattr(typer.core, "_click", None) or importlib.import_module("click")).exceptions


class OneLineUsageErrors(typer.core.TyperGroup):
    """Option and usage errors (``--workers 0``, an unknown option) as one line and exit code 2,
    like every other error, instead of click's boxed multi-line message."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _click_errors.ClickException as exc:
            ctx = getattr(exc, "ctx", None)
            if exc.__class__.__name__ == "NoArgsIsHelpError":  # bare `skelpipe` / `skelpipe CMD`: the help
                typer.echo(ctx.get_help() if ctx is not None else exc.format_message(), err=True)
            else:
                where = f" (see {ctx.command_path} --help)" if ctx is not None else ""
                typer.echo(f"skelpipe: error: {' '.join(exc.format_message().split())}{where}", err=True)
            sys.exit(exc.exit_code)
        except (typer.Abort, getattr(_click_errors, "Abort", typer.Abort)):
            typer.echo("skelpipe: aborted", err=True)
            sys.exit(1)
        sys.exit(code if isinstance(code, int) else 0)


def user_errors(fn: Callable, config: type[StageConfig] = StageConfig) -> Callable:
    """Turn SkelpipeError into ``skelpipe: <file>: <problem>`` and exit code 2 (no traceback);
    so is an OSError (read-only folder, name too long, disk full, a folder where a file goes).
    Ctrl-C: exit code 130 and the command's ``config.on_interrupt``."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SkelpipeError as exc:
            typer.echo(f"skelpipe: error: {exc.one_line()}", err=True)
            raise typer.Exit(2) from None
        except OSError as exc:
            where = ": ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
            what = exc.strerror or exc.__class__.__name__
            typer.echo(f"skelpipe: error: {where + ': ' if where else ''}{what}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo(f"skelpipe: interrupted; {config.on_interrupt}", err=True)
            raise typer.Exit(130) from None
    return wrapper


def _nested_config(annotation: Any) -> type[StageConfig] | None:
    """The config class of a field typed ``SomeConfig`` or ``SomeConfig | None``."""
    args = typing.get_args(annotation) if isinstance(annotation, types.UnionType) or \
        typing.get_origin(annotation) is typing.Union else (annotation,)
    for a in args:
        if isinstance(a, type) and issubclass(a, StageConfig):
            return a
    return None


def _cli_type(info: Any, form: dict) -> Any:
    """The type typer parses for a field: its declared ``cli_type``, else its own type with
    tuples as lists and ``X | None`` as X."""
    if form.get("type"):
        return CLI_TYPES[form["type"]]
    ann = info.annotation
    if isinstance(ann, types.UnionType) or typing.get_origin(ann) is typing.Union:
        ann = next(a for a in typing.get_args(ann) if a is not type(None))
    if typing.get_origin(ann) is tuple:
        return list[typing.get_args(ann)[0]]
    return ann


def _bounds(info: Any) -> dict[str, Any]:
    """A number field's ``ge`` / ``le`` as typer's ``min`` / ``max`` (the error names the flag)."""
    out = {}
    for m in info.metadata:
        if getattr(m, "ge", None) is not None:
            out["min"] = m.ge
        if getattr(m, "le", None) is not None:
            out["max"] = m.le
    return out


def _default_text(info: Any) -> str:
    """`` (default: X)`` for a plain default, names joined by commas (none for None, False, empty
    or structured values)."""
    value = info.default
    if isinstance(value, tuple) and value and all(isinstance(v, str) for v in value):
        value = ",".join(value)
    if info.is_required() or value is None or isinstance(value, bool) or not isinstance(value, (str, int, float, Path)):
        return ""
    return f" (default: {value})" if value != "" else ""


def _parameters(config: type[StageConfig], prefix: str = "", skip: tuple[str, ...] = (),
                optional: bool = False) -> list[tuple[str, Any]]:
    """(parameter name, inspect.Parameter) of every command-line field (and input) of ``config``.
    optional: no option is required on the command line (a YAML file may give it; the config's
    validation says what is missing)."""
    out = []
    for name, info in (config.model_fields | config.cli_inputs).items():
        form = cli_form(info)
        if not form.get("cli") or name in skip:
            continue
        nested = _nested_config(info.annotation)
        if nested is not None:
            out += _parameters(nested, prefix=f"{prefix}{name}__", skip=tuple(form.get("shared", ())))
            _add_yaml_flag(out, nested, f"{prefix}{name}__")
            continue
        kind = _cli_type(info, form)
        text = (info.description or "") + _default_text(info)
        flag = form.get("flag") or "--" + name.replace("_", "-")
        bounds = _bounds(info) if kind in (int, float) else {}
        if form.get("argument"):
            param: Any = typer.Argument(help=text, show_default=False, **bounds)
        else:
            param = typer.Option(flag, *([form["short"]] if form.get("short") else []), help=text, show_default=False,
                                 **bounds)
        required = info.is_required() and not optional
        if kind is bool:
            annotation, default = Annotated[bool, param], False
        else:
            annotation, default = Annotated[kind if required else kind | None, param], None
        pname = prefix + name
        out.append((pname, inspect.Parameter(pname, inspect.Parameter.KEYWORD_ONLY,
                                             default=inspect.Parameter.empty if required else default,
                                             annotation=annotation)))
    return out


def _values(config: type[StageConfig], given: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """The config's values from the parsed command line: options not given are left out (the
    config's defaults apply), nested configs are built from their flags over their YAML."""
    values: dict[str, Any] = {}
    fields = [(n, i) for n, i in config.model_fields.items() if cli_form(i).get("cli")]
    for name, info in sorted(fields, key=lambda f: _nested_config(f[1].annotation) is not None):  # plain ones first
        form = cli_form(info)
        nested = _nested_config(info.annotation)
        if nested is not None:
            value = _nested_value(nested, given, f"{prefix}{name}__", {k: values.get(k) for k in form.get("shared", ())})
            if value is not None:
                values[name] = value
            continue
        value = given.get(prefix + name)
        if value is None or value is False:
            continue
        values[name] = value
    for name in config.cli_inputs:
        value = given.get(prefix + name)
        if value is not None and value is not False:     # identity: 0.0 is a value
            values[name] = value
    return values


def _nested_value(nested: type[StageConfig], given: dict[str, Any], prefix: str, shared: dict[str, Any]):
    """A nested config's values from its flags (a dict), or the config from its flags over its
    YAML file (errors name the file); None when neither is given."""
    inner = _values(nested, given, prefix) | {k: v for k, v in shared.items() if v is not None}
    yaml_path = given.get(prefix + "yaml")
    if yaml_path is None:          # the flags given, validated with the outer config
        return inner or None
    base = load_yaml_mapping(yaml_path, nested.model_fields, what=nested.config_name)
    try:
        return nested(**(base | inner))
    except BadConfig as exc:
        raise BadConfig(yaml_path, exc.problem) from None


def _add_yaml_flag(params: list, nested: type[StageConfig], prefix: str) -> None:
    if nested.config_flag:
        params.append((prefix + "yaml", inspect.Parameter(
            prefix + "yaml", inspect.Parameter.KEYWORD_ONLY, default=None,
            annotation=Annotated[Path | None, typer.Option(nested.config_flag,
                                                           help=f"YAML of {nested.config_help}; flags win.")])))


def entry_point(path: str) -> Callable[[Any], Any]:
    """The function ``"package.module:function"``, imported when first called (so ``--help``
    does not import the stages)."""
    module, _, name = path.partition(":")

    def run(cfg: Any) -> Any:
        return getattr(importlib.import_module(module), name)(cfg)
    return run


def config_command(app: typer.Typer, name: str, config: type[StageConfig], run: str | Callable[[Any], Any],
                   help: str, wrap: Callable[[Callable, type[StageConfig]], Callable] | None = None) -> Callable:
    """Register ``name`` on ``app``: its options are ``config``'s fields; it builds the config
    and calls ``run(config)`` (``run``: a function or its ``"module:function"`` path). A run that
    returns an int exits with it as status (``validate``: 1 when the dataset is invalid).
    ``wrap(command, config)``: a decorator applied around the command (:func:`user_errors` in the
    CLI)."""
    run = entry_point(run) if isinstance(run, str) else run
    params = _parameters(config, optional=config.config_flag is not None)
    if config.config_flag:                      # the whole config from a YAML file, flags winning
        _add_yaml_flag(params, config, "")

    def command(**given: Any) -> None:
        values = _values(config, given)
        path = given.get("yaml")
        if path is not None:
            base = load_yaml_mapping(path, config.model_fields, what=config.config_name)
            nested = {k for k in base if isinstance(base[k], dict) and k in values}
            merged = base | values | {k: base[k] | dict(values[k]) for k in nested}
            try:
                values = dict(config(**merged))
            except BadConfig as exc:
                raise BadConfig(path, exc.problem) from None
        status = run(config(**values))
        if isinstance(status, int) and not isinstance(status, bool) and status:
            raise typer.Exit(status)

    command.__signature__ = inspect.Signature([p for _, p in params])
    command.__annotations__ = {n: p.annotation for n, p in params}
    command.__doc__ = help
    command.__name__ = name.replace("-", "_") + "_cmd"
    handler = functools.wraps(command)(wrap(command, config)) if wrap is not None else command
    return app.command(name, help=help)(handler)


__all__ = ["OneLineUsageErrors", "config_command", "entry_point", "user_errors"]

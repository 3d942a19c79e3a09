"""The CLI's boundary, applied to every command in one place (:func:`harden_command`).

1. Types: a plain ``float``/``FloatRange`` option is replaced by a finite :class:`~cropline.cli.types.Number`.
2. Inputs and outputs: before the command runs, every parameter value that names an existing path (or a glob
   that matches some) is registered as an input (:func:`cropline.fileio.protect`), and every ``--out``/``--log``
   is checked against the output rule (:func:`cropline.fileio.check_output`): not an input, not inside or around
   one, not a symlink, a writable place, and not an existing output unless ``--force`` (and then only one that
   cropline wrote). Every later write is checked against the registered inputs again, in :mod:`cropline.fileio`.
"""

from __future__ import annotations

import functools
import glob
import os
from collections.abc import Iterator
from pathlib import Path

import click

from cropline.cli.types import Number

OUTPUT_OPTIONS = ("--out", "--log")
GLOB_CHARS = set("*?[")


def _tighten(param_type: click.ParamType) -> click.ParamType:
    if isinstance(param_type, click.FloatRange):
        return Number(param_type.min, param_type.max, min_open=param_type.min_open, max_open=param_type.max_open)
    if isinstance(param_type, click.IntRange):
        return param_type  # ints cannot be NaN; click checks the range
    if isinstance(param_type, click.types.FloatParamType):
        return Number()
    if isinstance(param_type, click.Tuple):
        return click.Tuple([_tighten(t) for t in param_type.types])
    return param_type


def _values(value) -> Iterator[str]:
    if isinstance(value, (str, Path)):
        yield str(value)
    elif isinstance(value, (list, tuple)):
        for v in value:
            yield from _values(v)


def _is_output(param: click.Parameter) -> bool:
    return isinstance(param, click.Option) and any(opt in OUTPUT_OPTIONS for opt in param.opts)


def input_paths(command: click.Command, params: dict) -> list[str]:
    """Existing paths named by the command's non-output parameters (globs expanded)."""
    found: list[str] = []
    for param in command.params:
        if _is_output(param) or param.name not in params:
            continue
        for text in _values(params[param.name]):
            if not text or len(text) > 4096 or "\0" in text:
                continue
            if GLOB_CHARS & set(text):
                found.extend(glob.glob(text)[:10_000])
            elif os.path.lexists(text):
                found.append(text)
    return found


CURRENT: list[str] = []  # the running command's path, for the safety net's message


def _check_io(command: click.Command, ctx: click.Context) -> None:
    from cropline.fileio import check_output, protect

    CURRENT[:] = [ctx.command_path]
    params = ctx.params
    own = set(getattr(command.callback, "cropline_out_owns", ()))
    inputs = input_paths(command, {k: v for k, v in params.items() if k not in own})
    protect(inputs)
    exists_ok = getattr(command.callback, "cropline_out_exists_ok", False)
    for param in command.params:
        if not _is_output(param):
            continue
        for text in _values(params.get(param.name)):
            force = bool(params.get("force", False)) or exists_ok
            check_output(text, inputs=inputs, force=force, option=param.opts[0])


def harden_command(command: click.Command) -> click.Command:
    """Apply the boundary to ``command`` and its subcommands (idempotent)."""
    seen: set[int] = set()

    def walk(cmd: click.Command) -> None:
        if id(cmd) in seen or getattr(cmd, "_cropline_hardened", False):
            return
        seen.add(id(cmd))
        for param in cmd.params:
            param.type = _tighten(param.type)
        if cmd.callback is not None:
            original = cmd.callback

            @functools.wraps(original)
            def callback(*args, __cmd=cmd, __original=original, **kwargs):
                _check_io(__cmd, click.get_current_context())
                return __original(*args, **kwargs)

            cmd.callback = callback
        cmd._cropline_hardened = True  # type: ignore[attr-defined]
        if isinstance(cmd, click.Group):
            for sub in cmd.commands.values():
                walk(sub)

    walk(command)
    return command


def out_exists_ok(*owns: str):
    """Mark a command whose ``--out`` may already exist without ``--force`` (the library decides: it resumes).

    ``owns`` names parameters whose files belong to the output (``train --resume runs/train/last.pt``): they are
    not protected as inputs, since the command updates them on purpose.
    """
    def mark(func):
        func.cropline_out_exists_ok = True
        func.cropline_out_owns = owns
        return func
    return mark

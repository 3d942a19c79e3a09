"""The ``cropline`` command: a click group whose subcommands live one module per group.

Subcommands are imported lazily, so ``cropline --help`` stays fast and a command whose optional
dependency is missing does not break the others. Library errors (:class:`cropline.errors.CroplineError`)
become one line on stderr and the error's exit code, never a traceback. Every loaded command is passed through
:func:`cropline.cli.types.harden_command`, so no numeric option accepts NaN or infinity.

Anything else that escapes a command is a bug: the safety net prints one line naming the command and a file
holding the traceback, and exits with 70 (EX_SOFTWARE). An interrupt exits with 130 (SIGINT) / 143 (SIGTERM).
"""

from __future__ import annotations

import datetime
import errno
import importlib
import os
import sys
import tempfile
import traceback

import click

from cropline import __version__
from cropline.cli.boundary import harden_command
from cropline.errors import CroplineError

EXIT_INTERNAL = 70  # sysexits.h EX_SOFTWARE

# command name -> "module:attribute"; each module is a thin layer over library functions.
COMMANDS: dict[str, str] = {
    "geometry": "cropline.cli.geometry:geometry",
    "synth": "cropline.cli.synth:synth",
    "offset": "cropline.cli.offset:offset",
    "eval": "cropline.cli.evaluate:evaluate",
    "dataset": "cropline.cli.dataset:dataset",
    "model": "cropline.cli.model:model",
    "train": "cropline.cli.train:train",
    "val": "cropline.cli.val:val",
    "predict": "cropline.cli.predict:predict",
    "export": "cropline.cli.export:export",
    "bench": "cropline.cli.bench:bench",
    "calibrate": "cropline.cli.calibrate:calibrate",
    "simulate": "cropline.cli.simulate:simulate",
    "gnss": "cropline.cli.gnss:gnss",
    "replay": "cropline.cli.replay:replay",
}


class LazyGroup(click.Group):
    """A group that imports a subcommand's module only when that subcommand is used."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if self._load(name) is not None)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        return self._load(cmd_name)

    @staticmethod
    def _load(name: str) -> click.Command | None:
        target = COMMANDS.get(name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:  # command not built yet; any other missing module is a real error
                return None
            raise
        return harden_command(getattr(module, attr))

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """Like click's, but a usage error is one line (``Error: ...; see cropline offset --help``)."""
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            rv = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except click.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx is not None else "cropline"
            where = "cropline" + where[len(where.split()[0]):] if where else "cropline"
            click.echo(f"Error: {exc.format_message()} (see `{where} --help`)", err=True)
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            click.echo(f"Error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        except click.exceptions.Abort:
            click.echo("interrupted", err=True)
            sys.exit(130)
        sys.exit(rv if isinstance(rv, int) else 0)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except CroplineError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException, SystemExit):
            raise
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(130)
        except BrokenPipeError:  # `cropline ... | head`: the reader left; nothing to report
            sys.exit(141)
        except OSError as exc:
            if exc.errno not in _STORAGE_ERRNOS:
                _internal_error(ctx, exc)
            where = f": {exc.filename}" if exc.filename else ""
            click.echo(f"Error: {exc.strerror or exc}{where}", err=True)
            sys.exit(1)
        except Exception as exc:  # the safety net; each known case is fixed at its cause
            _internal_error(ctx, exc)


#: ``errno`` values that say the machine refused (a full, read-only, failing or forbidden disk), not that
#: cropline failed: one line, exit 1, no crash report.
_STORAGE_ERRNOS = frozenset(getattr(errno, name) for name in ("ENOSPC", "EDQUOT", "EROFS", "EFBIG", "EIO",
                                                               "EACCES", "EPERM") if hasattr(errno, name))


def _internal_error(ctx: click.Context, exc: BaseException) -> None:
    """One line naming the crash report (if one can be written: the disk may be what failed), exit 70."""
    try:
        report = f"details in {_write_crash_report(ctx, exc)}"
    except Exception as report_exc:  # noqa: BLE001 - the message must still reach the user
        report = f"no crash report ({type(report_exc).__name__}: {report_exc})"
    from cropline.cli.boundary import CURRENT

    command = "cropline" + (CURRENT[0][len(CURRENT[0].split()[0]):] if CURRENT else "")
    click.echo(f"Error: internal error in `{command}`: {type(exc).__name__}: {str(exc)[:200]}; "
               f"{report}, please report it", err=True)
    sys.exit(EXIT_INTERNAL)


def _write_crash_report(ctx: click.Context, exc: BaseException) -> str:
    """The traceback, the command line and versions, in a temporary file whose path the user can send."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    fd, path = tempfile.mkstemp(prefix=f"cropline-error-{stamp}-", suffix=".log")
    with os.fdopen(fd, "w") as fh:
        fh.write(f"cropline {__version__}, python {sys.version.split()[0]}\n")
        fh.write("argv: " + " ".join(sys.argv) + "\n\n")
        fh.write("".join(traceback.format_exception(type(exc), exc, exc.__traceback__)))
    return path


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="cropline")
@click.option("--strict", is_flag=True, help="Refuse unknown keys in camera files (default: warn and ignore them).")
def cli(strict: bool) -> None:
    """cropline: crop-row perception and implement guidance.

    \b
    Example:
      cropline synth video --out drive/ && cropline offset drive/drive.mp4 --calib drive/camera.yaml --out run/
    """
    import warnings

    # library warnings reach a user as one line each, not Python's two-line "file:line: UserWarning" form
    warnings.showwarning = lambda message, category, filename, lineno, file=None, line=None: click.echo(
        f"warning: {message}", err=True)
    from cropline.geometry.camfile import STRICT_KEYS

    STRICT_KEYS[0] = strict  # per invocation (tests run many in one process)


def main() -> None:
    cli()

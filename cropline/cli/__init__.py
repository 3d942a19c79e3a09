"""The ``cropline`` command: a click group whose subcommands live one module per group.

Subcommands are imported lazily, so ``cropline --help`` stays fast and a command whose optional
dependency is missing does not break the others. Library errors (:class:`cropline.errors.CroplineError`)
become one line on stderr and the error's exit code, never a traceback.
"""

from __future__ import annotations

import importlib
import sys

import click

from cropline import __version__
from cropline.errors import CroplineError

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
        return getattr(module, attr)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except CroplineError as exc:
            click.echo(f"Error: {exc}", err=True)
            sys.exit(exc.exit_code)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="cropline")
def cli() -> None:
    """cropline: crop-row perception and implement guidance.

    \b
    Example:
      cropline synth video --out drive/ && cropline offset drive/drive.mp4 --calib drive/camera.yaml --out run/
    """


def main() -> None:
    cli()

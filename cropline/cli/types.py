"""Option types: the one place where command-line values are checked.

Every numeric option of every command goes through :class:`Number` (directly, or through the composite types
below), so NaN, ±inf, values outside the option's physical range and malformed text are refused the same way:
click's "Invalid value for '--row-spacing-mm': ..." with the allowed range, exit 2, before any work is done.

Ranges are *plausibility* bounds, not tuning: they refuse what cannot be meant (a 0 mm row spacing, 300 km/h on
a tractor, a 100,000 px network input) and accept everything a real field or rig might use. A plain
``type=float``/``FloatRange`` that slips into a command is tightened by
:func:`cropline.cli.boundary.harden_command` (applied to every command the CLI loads), so a new option cannot
reintroduce NaN.
"""

from __future__ import annotations

import math
import re

import click


def _fmt(x: float) -> str:
    return f"{x:g}"


class Number(click.ParamType):
    """A finite number within ``[min, max]`` (either end may be open or absent); ``integer`` for counts.

    ``unit`` only decorates the message (``must be in (0, 5000] mm``).
    """

    def __init__(self, min: float | None = None, max: float | None = None, *, min_open: bool = False,
                 max_open: bool = False, integer: bool = False, unit: str = "", multiple_of: int | None = None) -> None:
        self.min, self.max = min, max
        self.min_open, self.max_open = min_open, max_open
        self.integer = integer
        self.unit = unit
        self.multiple_of = multiple_of
        self.name = "integer" if integer else "number"

    def range_text(self) -> str:
        lo = "-inf" if self.min is None else _fmt(self.min)
        hi = "inf" if self.max is None else _fmt(self.max)
        left = "(" if self.min_open or self.min is None else "["
        right = ")" if self.max_open or self.max is None else "]"
        unit = f" {self.unit}" if self.unit else ""
        extra = f", a multiple of {self.multiple_of}" if self.multiple_of else ""
        return f"{left}{lo}, {hi}{right}{unit}{extra}"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:  # noqa: ARG002
        return "INTEGER" if self.integer else "FLOAT"

    def check(self, value: float, param: click.Parameter | None, ctx: click.Context | None) -> float:
        """Range-check an already parsed number (used by the composite types too)."""
        if not math.isfinite(value):
            self.fail(f"{value} is not a finite number; allowed: {self.range_text()}", param, ctx)
        lo_bad = self.min is not None and (value <= self.min if self.min_open else value < self.min)
        hi_bad = self.max is not None and (value >= self.max if self.max_open else value > self.max)
        if lo_bad or hi_bad:
            self.fail(f"{_fmt(value)} is out of range; allowed: {self.range_text()}", param, ctx)
        if self.multiple_of and int(value) % self.multiple_of:
            self.fail(f"{_fmt(value)} is not a multiple of {self.multiple_of}; allowed: {self.range_text()}",
                      param, ctx)
        return value

    def convert(self, value, param, ctx):
        if isinstance(value, bool):
            self.fail(f"{value!r} is not a number", param, ctx)
        if isinstance(value, (int, float)):
            number = float(value)
        else:
            text = str(value).strip()
            try:
                number = float(text)  # also reads "1e3", "nan", "inf": refused below with the range
            except ValueError:
                kind = "an integer" if self.integer else "a number"
                self.fail(f"{text!r} is not {kind}; allowed: {self.range_text()}", param, ctx)
        number = self.check(number, param, ctx)
        if self.integer:
            if not number.is_integer():
                self.fail(f"{_fmt(number)} is not an integer; allowed: {self.range_text()}", param, ctx)
            return int(number)
        return number

    def __repr__(self) -> str:
        return f"Number{self.range_text()}"


def Count(min: int = 1, max: int | None = 1_000_000, **kw) -> Number:  # noqa: N802 (reads like a type)
    """A whole number (frames, epochs, workers...)."""
    return Number(min, max, integer=True, **kw)


class NumberList(click.ParamType):
    """``a,b,c`` (or ``A:B:C`` with ``sep=":"``): ``length`` numbers (or 1..``max_items``), each an ``item``."""

    name = "list"

    def __init__(self, item: Number, *, sep: str = ",", length: int | None = None, max_items: int = 100,
                 metavar: str | None = None) -> None:
        self.item, self.sep, self.length, self.max_items = item, sep, length, max_items
        self.metavar = metavar or self.sep.join(["N"] * (length or 2)) + ("" if length else f"{self.sep}...")

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:  # noqa: ARG002
        return self.metavar

    def parts(self, value, param, ctx) -> list[str]:
        if isinstance(value, (list, tuple)):
            return [str(v) for v in value]
        text = str(value).strip()
        parts = [p.strip() for p in text.split(self.sep)]
        if any(p == "" for p in parts):
            self.fail(f"{text!r}: expected {self.metavar} (an empty item)", param, ctx)
        return parts

    def convert(self, value, param, ctx):
        parts = self.parts(value, param, ctx)
        if self.length is not None and len(parts) != self.length:
            self.fail(f"{value!r}: expected {self.length} values like {self.metavar}, got {len(parts)}", param, ctx)
        if not 1 <= len(parts) <= self.max_items:
            self.fail(f"{value!r}: expected 1 to {self.max_items} values", param, ctx)
        return tuple(self.item.convert(p, param, ctx) for p in parts)


class Ratios(NumberList):
    """``A:B:C`` split ratios: non-negative, finite, summing to more than zero; normalised to fractions."""

    def __init__(self, length: int = 3) -> None:
        super().__init__(Number(0, 1e6), sep=":", length=length, metavar=":".join("ABC"[:length]))

    def convert(self, value, param, ctx):
        values = super().convert(value, param, ctx)
        total = sum(values)
        if total <= 0:
            self.fail(f"{value!r}: the ratios add up to 0", param, ctx)
        return tuple(v / total for v in values)


class Grid(NumberList):
    """``WxH`` (or ``ROWSxCOLS``) of whole numbers, each in ``[min, max]``."""

    def __init__(self, min: int = 1, max: int = 10_000, metavar: str = "WxH") -> None:
        super().__init__(Number(min, max, integer=True), sep="x", length=2, metavar=metavar)

    def parts(self, value, param, ctx) -> list[str]:
        if isinstance(value, (list, tuple)):
            return [str(v) for v in value]
        return [p.strip() for p in str(value).strip().lower().split("x")]


class RowGap(NumberList):
    """``ROW:FROM_M:TO_M``: a stretch of one row without plants (row an integer in ``[-100, 100]``, 0 the centre
    row; from < to, metres along the rows in ``[-10000, 10000]``)."""

    def __init__(self) -> None:
        super().__init__(Number(-10_000, 10_000, unit="m"), sep=":", length=3, metavar="ROW:FROM_M:TO_M")

    def convert(self, value, param, ctx):
        parts = self.parts(value, param, ctx)
        if len(parts) != 3:
            self.fail(f"{value!r}: expected ROW:FROM_M:TO_M (e.g. 0:2:9), got {len(parts)} values", param, ctx)
        row = Number(-100, 100, integer=True).convert(parts[0], param, ctx)
        start, end = (self.item.convert(p, param, ctx) for p in parts[1:])
        if not start < end:
            self.fail(f"{value!r}: FROM_M must be less than TO_M", param, ctx)
        return int(row), start, end


def Pair(min: float | None = None, max: float | None = None, unit: str = "", metavar: str = "X,Y") -> NumberList:  # noqa: N802
    """``x,y``: two finite numbers."""
    return NumberList(Number(min, max, unit=unit), length=2, metavar=metavar)


class Device(click.ParamType):
    """``cpu``, ``cuda``, ``cuda:N`` or ``mps`` (and ``auto`` if allowed); a GPU this machine lacks is refused."""

    name = "device"
    PATTERN = re.compile(r"^(cpu|mps|cuda(:\d{1,2})?)$")

    def __init__(self, allow_auto: bool = False) -> None:
        self.allow_auto = allow_auto

    def convert(self, value, param, ctx):
        text = str(value).strip().lower()
        if self.allow_auto and text == "auto":
            return text
        if not self.PATTERN.match(text):
            choices = "auto, " if self.allow_auto else ""
            self.fail(f"{value!r} is not a device; use {choices}cpu, cuda, cuda:N or mps", param, ctx)
        if text == "cpu":
            return text
        import torch

        if text.startswith("cuda"):
            if not torch.cuda.is_available():
                self.fail(f"{text}: this machine has no CUDA device (torch {torch.__version__}); use cpu", param, ctx)
            index = int(text.split(":")[1]) if ":" in text else 0
            if index >= torch.cuda.device_count():
                self.fail(f"{text}: only {torch.cuda.device_count()} CUDA device(s) here", param, ctx)
        elif not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
            self.fail("mps: this machine has no Apple GPU; use cpu", param, ctx)
        return text


class Length(click.ParamType):
    """A length with a unit (``25mm``, ``2.5cm``, ``0.025m``), returned in millimetres.

    A bare number is millimetres (what the project uses everywhere); below 1 it is almost surely metres (ROS's
    convention) and gets a warning naming the option.
    """

    name = "length"
    UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}

    def __init__(self, min_mm: float = 0.0, max_mm: float = 10_000.0) -> None:
        self.number = Number(min_mm, max_mm, min_open=True, unit="mm")

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:  # noqa: ARG002
        return "LENGTH[mm|cm|m|in]"

    def convert(self, value, param, ctx):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return self.number.convert(value, param, ctx)
        text = str(value).strip().lower()
        match = re.fullmatch(r"([-+0-9.eE]+|nan|inf|-inf)\s*(mm|cm|m|in)?", text)
        if not match:
            self.fail(f"{value!r}: expected a length like 25mm, 2.5cm or 0.025m", param, ctx)
        number = Number().convert(match.group(1), param, ctx)
        unit = match.group(2)
        if unit is None and 0 < number < 1:
            name = param.opts[0] if param is not None and param.opts else "length"
            click.echo(f"warning: {name} {text} is read as {number:g} mm; write {text}m if you meant metres",
                       err=True)
        return self.number.convert(number * self.UNITS[unit or "mm"], param, ctx)


class OrKeyword(click.ParamType):
    """A keyword (e.g. ``intrinsics``) or a value of ``other``."""

    def __init__(self, other: click.ParamType, *keywords: str) -> None:
        self.other, self.keywords = other, keywords
        self.name = "|".join(keywords) + "|" + other.name

    def convert(self, value, param, ctx):
        if isinstance(value, str) and value.strip().lower() in self.keywords:
            return value.strip().lower()
        return self.other.convert(value, param, ctx)


IMG_SIZE = Number(32, 4096, integer=True, multiple_of=32, unit="px")  # a network input side (stride 32)

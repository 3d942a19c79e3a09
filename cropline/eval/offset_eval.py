"""Compare an ``offset`` run's per-frame CSV with a synthetic drive's ground truth.

Contracts (written by ``cropline offset`` and ``cropline synth video``):

- run CSV: ``frame,time_s,offset_mm,heading_deg,plants,rows,confidence,state,…`` — ``state`` one of
  :data:`STATES`; ``offset_mm`` empty or NaN when the run reports no offset;
- ground-truth CSV: ``frame,time_s,offset_mm,heading_deg,camera_offset_mm,…``.

Both use the project's sign convention: positive ``offset_mm`` = the implement is right of the row. The two are
joined on ``frame``. Errors (run − truth) are taken over the joined frames where the run reported a value;
"lost-row" frames are the joined frames whose state is not ``tracking`` (coasting, lost, no plants, bad frame),
whether or not an offset was reported. Heading errors are wrapped to ``(−180°, 180°]``.
"""

from __future__ import annotations

import csv
import io
import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cropline.errors import InputError
from cropline.fileio import read_text

#: The ground-truth columns :func:`read_ground_truth_csv` requires by default (what a plot of the truth needs).
GROUND_TRUTH_COLUMNS: tuple[str, ...] = ("frame", "time_s", "offset_mm", "heading_deg")
STATES: tuple[str, ...] = ("tracking", "coasting", "lost", "no_plants", "bad_frame")
TRACKING = "tracking"
#: Percentile reported beside RMSE and max.
ERROR_PERCENTILE = 95.0


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of one error series (run − truth), in its unit (mm or degrees).

    ``n`` is the number of frames it covers; every value is NaN when ``n`` is 0.
    """

    n: int
    rmse: float
    p95_abs: float
    max_abs: float
    mean: float

    @classmethod
    def of(cls, error: np.ndarray) -> ErrorStats:
        e = np.asarray(error, dtype=np.float64)
        e = e[np.isfinite(e)]
        if e.size == 0:
            return cls(0, math.nan, math.nan, math.nan, math.nan)
        a = np.abs(e)
        return cls(int(e.size), float(np.sqrt(np.mean(e * e))), float(np.percentile(a, ERROR_PERCENTILE)),
                   float(a.max()), float(e.mean()))


@dataclass(frozen=True)
class OffsetEvaluation:
    """A run against its ground truth.

    Attributes:
        frames_run, frames_truth: rows in each file.
        frames_joined: frames present in both.
        frames_with_offset: joined frames where the run reported an offset.
        lost_row_frames: joined frames whose state is not ``tracking``.
        states: joined frames per run state (every state of :data:`STATES`, and any other the file holds).
        offset_mm: error statistics of the offset, mm.
        heading_deg: error statistics of the heading, degrees (frames where both heading values are present).
        offset_column, heading_column: the run columns that were scored.
    """

    frames_run: int
    frames_truth: int
    frames_joined: int
    frames_with_offset: int
    lost_row_frames: int
    states: dict[str, int]
    offset_mm: ErrorStats
    heading_deg: ErrorStats
    offset_column: str
    heading_column: str
    # per joined frame: frame, offset_error_mm, heading_error_deg, state (for plots; not in to_dict)
    series: dict = field(default_factory=dict, repr=False, compare=False)

    def to_dict(self) -> dict:
        """Plain values for JSON (NaN becomes ``None``)."""
        out = asdict(self)
        out.pop("series", None)
        return _nan_to_none(out)

    def lines(self) -> list[str]:
        """A human-readable report, one fact per line."""
        o, h = self.offset_mm, self.heading_deg
        return [
            f"frames: run {self.frames_run}, truth {self.frames_truth}, joined {self.frames_joined}, "
            f"with offset {self.frames_with_offset}",
            f"offset error ({self.offset_column}, mm): RMSE {o.rmse:.2f}  p95 {o.p95_abs:.2f}  max {o.max_abs:.2f}  "
            f"mean {o.mean:+.2f}  over {o.n} frames",
            f"heading error ({self.heading_column}, deg): RMSE {h.rmse:.3f}  p95 {h.p95_abs:.3f}  "
            f"max {h.max_abs:.3f}  mean {h.mean:+.3f}  over {h.n} frames",
            f"lost-row frames (state != tracking): {self.lost_row_frames} of {self.frames_joined}  "
            + "  ".join(f"{k} {v}" for k, v in self.states.items()),
        ]


def evaluate_offset(run_csv: str | Path, truth_csv: str | Path, *, offset_column: str = "offset_mm",
                    heading_column: str = "heading_deg", truth_offset_column: str = "offset_mm",
                    truth_heading_column: str = "heading_deg") -> OffsetEvaluation:
    """Join a run's CSV with the ground truth on ``frame`` and measure the errors.

    ``offset_column`` may name another run column with an offset in mm (``raw_offset_mm``, the unfiltered
    measurement; ``paper_offset_mm``, the paper's image-space method) to score it the same way.
    """
    run = _read_csv(run_csv, ("frame", "state", offset_column, heading_column))
    truth = read_ground_truth_csv(truth_csv, columns=("frame", truth_offset_column, truth_heading_column))
    run_frames = _frames(run, run_csv)
    truth_frames = {int(f): i for i, f in enumerate(truth["frame"])}
    joined = sorted(set(run_frames) & set(truth_frames))
    if not joined:
        raise InputError("no frame number in common with the ground truth", path=run_csv,
                         hint=f"is {truth_csv} the ground truth of this drive?")
    r_rows = [run[run_frames[f]] for f in joined]
    t_index = np.array([truth_frames[f] for f in joined], dtype=np.int64)
    off_run = _numbers(r_rows, offset_column, run_csv, run_frames, joined)
    off_truth = truth[truth_offset_column][t_index]
    head_run = _numbers(r_rows, heading_column, run_csv, run_frames, joined)
    head_truth = truth[truth_heading_column][t_index]
    states = Counter(row["state"].strip() for row in r_rows)
    reported = np.isfinite(off_run)
    heading_error = np.where(reported, _wrap_deg(head_run - head_truth), np.nan)
    return OffsetEvaluation(
        frames_run=len(run), frames_truth=len(truth["frame"]), frames_joined=len(joined),
        frames_with_offset=int(reported.sum()),
        lost_row_frames=int(sum(n for s, n in states.items() if s != TRACKING)),
        states={**{s: states.get(s, 0) for s in STATES}, **{s: n for s, n in states.items() if s not in STATES}},
        offset_mm=ErrorStats.of(off_run - off_truth), heading_deg=ErrorStats.of(heading_error),
        offset_column=offset_column, heading_column=heading_column,
        series={"frame": np.asarray(joined), "offset_error_mm": off_run - off_truth,
                "heading_error_deg": heading_error, "state": [row["state"].strip() for row in r_rows]})


def plot_offset_errors(result: OffsetEvaluation, path: str | Path, title: str = "") -> Path:
    """Offset and heading error per frame (lost-row frames shaded) and the offset error's histogram, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cropline.fileio import atomic_path

    s = result.series
    frame, off, head = s["frame"], s["offset_error_mm"], s["heading_error_deg"]
    lost = np.array([st != TRACKING for st in s["state"]])
    fig = plt.figure(figsize=(11, 5.5))
    ax1 = fig.add_subplot(2, 3, (1, 2))
    ax2 = fig.add_subplot(2, 3, (4, 5), sharex=ax1)
    ax3 = fig.add_subplot(1, 3, 3)
    ax1.plot(frame, off, "-", lw=1, color="tab:blue")
    ax2.plot(frame, head, "-", lw=1, color="tab:green")
    for ax in (ax1, ax2):
        ax.axhline(0, color="k", lw=0.6)
        if lost.any():
            ax.fill_between(frame, 0, 1, where=lost, transform=ax.get_xaxis_transform(), color="red", alpha=0.12,
                            step="mid")
        ax.grid(alpha=0.3)
    o, h = result.offset_mm, result.heading_deg
    ax1.set_ylabel(f"{result.offset_column} − truth (mm)")
    ax1.set_title(f"offset RMSE {o.rmse:.2f} mm, p95 {o.p95_abs:.2f}, max {o.max_abs:.2f}; "
                  f"{result.lost_row_frames} frames not tracking (shaded)", fontsize=9)
    ax2.set_ylabel("heading − truth (deg)")
    ax2.set_xlabel("frame")
    ax2.set_title(f"heading RMSE {h.rmse:.3f} deg", fontsize=9)
    finite = off[np.isfinite(off)]
    ax3.hist(finite, bins=min(40, max(5, finite.size // 5)), color="tab:blue", alpha=0.8)
    ax3.set_xlabel("offset error (mm)")
    ax3.set_ylabel("frames")
    ax3.set_title("offset error distribution", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)


def read_ground_truth_csv(path: str | Path, *, columns: tuple[str, ...] = GROUND_TRUTH_COLUMNS
                          ) -> dict[str, np.ndarray]:
    """Read and validate a ground-truth CSV (``cropline synth video``'s ``ground_truth.csv``, ``--gt``).

    Returns ``columns`` as arrays (``frame`` int64, the others float64), one entry per row. Every cell of those
    columns must be a finite number and every ``frame`` a unique integer: a truth with a gap is not a truth.

    Raises:
        InputError: naming the file, and the line and column where it applies: not found, binary or not CSV,
            a missing column, an empty, non-numeric, NaN or infinite cell, a repeated frame, no rows.
    """
    rows = _read_csv(path, columns)
    if not rows:
        raise InputError("has a header but no rows", path=path, line=2)
    out: dict[str, np.ndarray] = {}
    for name in columns:
        if name == "frame":
            index = _frames(rows, path)
            out[name] = np.fromiter(index, dtype=np.int64, count=len(index))
            continue
        values = np.empty(len(rows))
        for i, row in enumerate(rows):
            text = row[name].strip()
            try:
                values[i] = float(text)
            except ValueError:
                shown = "an empty cell" if not text else repr(text[:30])
                raise InputError(f"{shown} is not a number", path=path, line=i + 2, field=name) from None
            if not math.isfinite(values[i]):
                raise InputError(f"{text!r} is not a finite number (the ground truth has a value in every frame)",
                                 path=path, line=i + 2, field=name)
        out[name] = values
    return out


def _read_csv(path: str | Path, required: tuple[str, ...]) -> list[dict[str, str]]:
    path = Path(path)
    text = read_text(path, "CSV")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        fields = reader.fieldnames or []
        rows = list(reader)
    except csv.Error as exc:
        raise InputError(f"cannot read it as CSV: {exc}", path=path) from None
    fields = [f.strip() for f in fields]
    for name in required:
        if name not in fields:
            raise InputError(f"no column {name!r} (columns: {', '.join(fields) or 'none'})", path=path, line=1,
                             field=name)
    return [{(k or "").strip(): (v or "") for k, v in row.items()} for row in rows]


def _frames(rows: list[dict[str, str]], path: str | Path) -> dict[int, int]:
    """``frame`` number → row index; the line numbers in errors count the header as line 1."""
    index: dict[int, int] = {}
    for i, row in enumerate(rows):
        text = row["frame"].strip()
        try:
            frame = int(text)
        except ValueError:
            raise InputError(f"frame {text!r} is not an integer", path=path, line=i + 2, field="frame") from None
        if frame in index:
            raise InputError(f"frame {frame} appears twice (first on line {index[frame] + 2})", path=path,
                             line=i + 2, field="frame")
        index[frame] = i
    return index


def _numbers(rows: list[dict[str, str]], column: str, path: str | Path, frames: dict[int, int],
             joined: list[int]) -> np.ndarray:
    """A column as float64; empty cells and ``nan`` are NaN, anything else unparsable is an error."""
    out = np.empty(len(rows))
    for i, row in enumerate(rows):
        text = row[column].strip()
        if not text:
            out[i] = np.nan
            continue
        try:
            out[i] = float(text)
        except ValueError:
            raise InputError(f"{text!r} is not a number", path=path, line=frames[joined[i]] + 2,
                             field=column) from None
        if math.isinf(out[i]):
            raise InputError(f"{text!r} is not a finite number (leave the cell empty for no value)", path=path,
                             line=frames[joined[i]] + 2, field=column)
    return out


def _wrap_deg(angle: np.ndarray) -> np.ndarray:
    """Wrap degrees to ``(−180, 180]``."""
    return 180.0 - np.mod(180.0 - angle, 360.0)


def _nan_to_none(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    return value

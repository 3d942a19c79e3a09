"""The offset filter alone, replayed on the measurements a real pipeline run gave: variants in milliseconds.

A rendered drive through the whole pipeline costs seconds a frame's worth of detection and fitting; the filter
costs 0.5 ms. To compare filter settings, ``capture`` runs the pipeline once per drive and stores every call to
the filter (time, speed, the :class:`~cropline.offset.measure.OffsetMeasurement` or its absence) with the drive's
true offset; ``replay`` then feeds those calls to a fresh :class:`~cropline.offset.filter.OffsetFilter` per
variant and scores filtered against raw, drive by drive.

    python benchmarks/filter_replay.py capture runs/bench_curved --out runs/filter_capture [--ground-map-m 6]
    python benchmarks/filter_replay.py replay runs/filter_capture [--set slip_process_mm=20 ...] [--variants]

``capture`` takes folders of drives rendered by ``benchmarks/rows_curved.py`` (each with ``drive.mp4``,
``camera.yaml``, ``ground_truth.csv`` and ``drive.json``). ``replay --variants`` runs the settings tried in
session 13 (docs/rows.md, "Why the filter cannot beat raw by much once the map is on"); ``--set`` one of your own.
It also prints the structure of the raw error over the second half of each drive: its lag-1 autocorrelation and
its white part ``std(Δe)/√2``, the most any filter could take out without knowing the truth.

**What the replay leaves out.** In the pipeline the filter feeds back into the fit: its prediction chooses the
target row and the heading search, its curvature tracker is the curve's prior. The replay keeps the measurements
of the captured run, so it scores a variant as if that feedback were unchanged. Check a variant worth keeping with
``rows_curved.py``, which runs the whole pipeline.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))  # rows_curved's drive loop

from cropline.offset.filter import FilterConfig, OffsetFilter  # noqa: E402
from cropline.offset.measure import OffsetMeasurement  # noqa: E402
from cropline.rows.ground_map import DEFAULT_LENGTH_MM  # noqa: E402

#: The settings tried in session 13, by name: changes to :class:`FilterConfig`'s defaults.
VARIANTS: dict[str, dict] = {
    "default": {},
    "fixed filter (adaptive=False)": {"adaptive": False},
    "slip ×2 (10 mm, 0.4°)": {"slip_process_mm": 10.0, "heading_slip_deg": 0.4},
    "slip ×4 (20 mm, 0.8°)": {"slip_process_mm": 20.0, "heading_slip_deg": 0.8},
    "slip ×8 (40 mm, 1.6°)": {"slip_process_mm": 40.0, "heading_slip_deg": 1.6},
    "steer 20 °/m/√m": {"steer_process_deg_per_m": 20.0},
    "steer 40 °/m/√m": {"steer_process_deg_per_m": 40.0},
    "fit noise ×1": {"fit_noise_scale": 1.0},
    "no online noise factor": {"fit_adapt": (1.0, 1.0)},
    "no line doubt": {"field_curvature_1pm": 1e-6},
    "no manoeuvre model": {"manoeuvre_factor": 1.0},
}


def capture_drive(drive: Path, out: Path, ground_map_mm: float, map_yaw: str) -> Path:
    """Run the pipeline over one rendered drive (``rows_curved.py``'s own loop) and write what it gave the filter
    each frame, with the truth, to ``out/<drive>.json``. A frame's filter input is its time, the pipeline's
    speed and the frame's measurement (``FrameResult.measurement``, or none)."""
    from rows_curved import _video_frames

    from cropline.geometry import load_camera_file
    from cropline.offset.pipeline import PipelineConfig
    from cropline.synth.drive import read_ground_truth

    speed_kmh = float(json.loads((drive / "drive.json").read_text())["drive"]["speed_kmh"])
    cam = load_camera_file(drive / "camera.yaml")
    cfg = PipelineConfig(speed_mps=speed_kmh / 3.6, implement_xy_tractor_mm=tuple(cam.implement_xy_tractor_mm),
                         ground_map_mm=ground_map_mm, ground_map_yaw=map_yaw)
    gt = read_ground_truth(drive / "ground_truth.csv")
    calls = [{"t_s": r.time_s, "speed_mps": cfg.speed_mps, "reason": r.message if r.measurement is None else "",
              "m": None if r.measurement is None else dataclasses.asdict(r.measurement)}
             for r in _video_frames(drive, cfg, gt)]
    target = out / f"{drive.name}.json"
    target.write_text(json.dumps({"drive": drive.name, "row_spacing_mm": cfg.row.row_spacing_mm,
                                  "lever_arm_mm": float(cfg.implement_xy_tractor_mm[1]),
                                  "ground_map_mm": ground_map_mm, "map_yaw": map_yaw, "calls": calls,
                                  "truth_offset_mm": [float(v) for v in gt["offset_mm"][:len(calls)]]}))
    return target


def replay(record: dict, config: FilterConfig) -> tuple[np.ndarray, np.ndarray]:
    """Filtered and raw offset errors (mm) of one captured drive under ``config``, frames where both exist."""
    f = OffsetFilter(config, row_spacing_mm=record["row_spacing_mm"], lever_arm_mm=record["lever_arm_mm"])
    fil, raw = [], []
    for call, truth in zip(record["calls"], record["truth_offset_mm"], strict=True):
        m = None if call["m"] is None else OffsetMeasurement(**call["m"])
        out = f.step(call["t_s"], m, speed_mps=call["speed_mps"], reason_if_none=call["reason"])
        fil.append(out.offset_mm - truth)
        raw.append(m.offset_mm - truth if m is not None else math.nan)
    fil, raw = np.asarray(fil), np.asarray(raw)
    both = np.isfinite(fil) & np.isfinite(raw)
    return fil[both], raw[both]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


def score(records: dict[str, dict], config: FilterConfig) -> dict[str, tuple[float, float]]:
    """``{drive: (filtered RMSE, raw RMSE)}`` in mm."""
    out = {}
    for name, rec in records.items():
        fil, raw = replay(rec, config)
        out[name] = (_rms(fil), _rms(raw))
    return out


def _groups(names) -> dict[str, list[str]]:
    groups: dict[str, list[str]] = {}
    for n in sorted(names):
        groups.setdefault(n.split("_")[0], []).append(n)
    return groups


def summary_row(label: str, rows: dict[str, tuple[float, float]]) -> str:
    cells = []
    for names in _groups(rows).values():
        f = np.array([rows[n][0] for n in names])
        r = np.array([rows[n][1] for n in names])
        cells.append(f"{f.mean():.2f} / {r.mean():.2f}, {int((f > r).sum())} of {len(names)}, "
                     f"{float(np.max(f - r)):+.2f}")
    return f"| {label} | " + " | ".join(cells) + " |"


def error_structure(records: dict[str, dict]) -> str:
    """Per camera: the raw error's lag-1 autocorrelation and white part over each drive's second half."""
    lines = ["| camera | drives | raw error std, 2nd half (mm) | lag-1 autocorrelation | white part std(Δe)/√2 (mm) |",
             "|---|---|---|---|---|"]
    for cam, names in _groups(records).items():
        sd, ac, white = [], [], []
        for n in names:
            _, raw = replay(records[n], FilterConfig())
            e = raw[len(raw) // 2:]
            if len(e) < 6:
                continue
            c = e - e.mean()
            sd.append(float(c.std()))
            ac.append(float(np.corrcoef(c[:-1], c[1:])[0, 1]) if c.std() > 0 else math.nan)
            white.append(float(np.diff(e).std() / math.sqrt(2)))
        if sd:
            lines.append(f"| {cam} | {len(sd)} | {np.mean(sd):.2f} | {np.nanmean(ac):.2f} "
                         f"({np.nanmin(ac):.2f} … {np.nanmax(ac):.2f}) | {np.mean(white):.2f} |")
    return "\n".join(lines)


def _parse_set(items: list[str]) -> dict:
    fields = {f.name: f for f in dataclasses.fields(FilterConfig)}
    changes = {}
    for item in items:
        name, _, value = item.partition("=")
        if name not in fields:
            raise SystemExit(f"--set: FilterConfig has no field {name!r} (fields: {', '.join(fields)})")
        v = json.loads(value) if value[:1] in "[(" or value in ("true", "false") else value
        if isinstance(v, str):
            v = float(v)
        changes[name] = tuple(v) if isinstance(v, list) else v
    return changes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    cap = sub.add_parser("capture", help="run the pipeline over rendered drives and store the filter's inputs")
    cap.add_argument("folders", nargs="+", type=Path, help="folders of drives (rows_curved.py --out)")
    cap.add_argument("--out", type=Path, required=True)
    cap.add_argument("--ground-map-m", type=float, default=DEFAULT_LENGTH_MM / 1000.0,
                     help="0: no ground map (default: cropline offset's)")
    cap.add_argument("--map-yaw", choices=("gyro", "points"), default="points",
                     help="what turns the map: the drive's yaw.csv (gyro) or the plants (the CLI's default)")
    rep = sub.add_parser("replay", help="score filter settings on captured drives")
    rep.add_argument("capture", type=Path)
    rep.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="a FilterConfig change")
    rep.add_argument("--variants", action="store_true", help="also the settings tried in session 13")
    args = ap.parse_args()
    if args.cmd == "capture":
        args.out.mkdir(parents=True, exist_ok=True)
        drives = sorted(d for f in args.folders for d in f.iterdir()
                        if (d / "drive.mp4").is_file() and (d / "drive.json").is_file())
        from tqdm import tqdm

        for d in tqdm(drives, desc="capture", unit="drive"):
            if not (args.out / f"{d.name}.json").is_file():
                capture_drive(d, args.out, args.ground_map_m * 1000.0, args.map_yaw)
        return
    records = {p.stem: json.loads(p.read_text()) for p in sorted(args.capture.glob("*.json"))}
    if not records:
        raise SystemExit(f"replay: no captured drives in {args.capture}")
    cams = list(_groups(records))
    print(f"{len(records)} drives from {args.capture}. Per camera: mean filtered / raw RMSE (mm), drives where "
          "filtered > raw, largest filtered − raw (mm)\n")
    print("| variant | " + " | ".join(cams) + " |")
    print("|---|" + "---|" * len(cams))
    variants = dict(VARIANTS) if args.variants else {"default": {}}
    if args.set:
        variants["--set " + " ".join(args.set)] = _parse_set(args.set)
    for label, changes in variants.items():
        print(summary_row(label, score(records, dataclasses.replace(FilterConfig(), **changes))))
    print("\nThe raw error's structure (default filter's frames):\n")
    print(error_structure(records))


if __name__ == "__main__":
    main()

"""Fuzz the pipeline's stages through their plain-data interfaces, and print every exception or bad output.

The hostile audit (``benchmarks/hostile_audit.py``) attacks the CLI. This script calls the library stages directly,
with inputs no CLI check filters: random, degenerate and extreme numbers. It found four bugs in session 9, each now
fixed and covered by a test:

- ``fit_rows`` raised on NaN or 1e300 points, and on a NaN slope prior;
- the image-space rows' listed rows had no bound, which ended in a ``MemoryError``;
- the classical detector raised on a 1 × 1 index;
- the filter overflowed on 1e300 or 1e-300 in a measurement's fields, and on day-long gaps.

Stages and what each run checks:

* ``fit``: :func:`cropline.rows.fit.fit_rows` (every method), :func:`~cropline.offset.measure.measure_offset` and
  :func:`~cropline.rows.height.estimate_point_height` and :func:`~cropline.rows.spacing.check_spacing` (spacings
  100–3000 mm, curvatures up to 1e300) on random rows, weeds, coincident points, one forward distance, and
  NaN/inf/1e300 points. A finite offset or none, never an exception; the spacing check finite, under 0.5 s.
* ``image_rows``: :meth:`~cropline.rows.image_rows.ImageRowDetector.from_points` and the mask path. The inputs are
  random points, perspective rows, clusters at 1e7 px, horizontal lines and NaN points, on images of 8 … 2000 px.
  No exception, ``u_px`` bounded, under 2 s a call.
* ``classical``: :class:`~cropline.detect.classical.ClassicalDetector` on noise, black, white and pure-green
  images of 1 … 900 px at work scales 1, 0.5 and 0.01.
* ``filter``: :class:`~cropline.offset.filter.OffsetFilter` fed measurements whose fields are random,
  NaN/inf, 1e±300 or of any magnitude from 1e-12 to 1e12, at odd frame times. It must raise nothing, and it must never track a non-finite offset or one beyond 1 km.

    python benchmarks/fuzz_stages.py                 # all stages, ~1 min
    python benchmarks/fuzz_stages.py --stages fit filter --cases 2000
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
import warnings
from collections import Counter

import numpy as np

from cropline.detect.classical import ClassicalDetector
from cropline.offset.filter import FilterConfig, OffsetFilter
from cropline.offset.measure import OffsetMeasurement, measure_offset
from cropline.rows.fit import FIT_METHODS, RowFitConfig, fit_rows
from cropline.rows.height import estimate_point_height
from cropline.rows.image_rows import ImageRowDetector
from cropline.rows.spacing import check_spacing

STAGES = ("fit", "image_rows", "classical", "filter")
EXTREME = (0.0, 1.0, -1.0, 1e300, -1e300, 1e-300, math.nan, math.inf, -math.inf)


def fuzz_fit(rng: np.random.Generator, cases: int, fails: Counter) -> None:
    cfg = RowFitConfig()
    camera = np.array([0.0, -1000.0, 1500.0])
    for case in range(cases):
        n, kind = int(rng.integers(0, 600)), case % 6
        if kind == 0:
            xy = rng.uniform(-3000, 3000, (n, 2)) + [0, 4000]
        elif kind == 1:  # rows, a slope and a curve
            k, y = rng.integers(-3, 4, n), rng.uniform(1000, 8000, n)
            xy = np.column_stack([k * 750 + rng.normal(0, 20, n) + 0.05 * y + 1e-5 * y * y, y])
        elif kind == 2:
            xy = rng.normal(0, 1, (n, 2)) * rng.choice([1e-6, 1, 1e6, 1e12])
        elif kind == 3:  # all one point
            xy = np.tile(rng.uniform(-1000, 1000, (1, 2)), (n, 1))
        elif kind == 4:  # one forward distance
            xy = np.column_stack([rng.uniform(-3000, 3000, n), np.full(n, 3000.0)])
        else:
            xy = rng.uniform(-3000, 3000, (n, 2))
            if n:
                xy[rng.integers(0, n, max(1, n // 5))] = rng.choice([np.nan, np.inf, -np.inf, 1e300])
        w = np.ones(n) if case % 3 == 0 else rng.uniform(0, 1, n)
        method = FIT_METHODS[case % len(FIT_METHODS)]
        try:
            fit = fit_rows(xy, w, method=method, config=cfg, slope_prior=[None, 0.1, 1e9, math.nan][case % 4],
                           curvature_prior=(0.001, 0.002) if case % 4 == 1 else None, seed=case)
            m = measure_offset(fit, (0.0, 0.0), cfg, xy, w)
            if m is not None and not math.isfinite(m.offset_mm):
                fails[("fit", "non-finite offset", method)] += 1
            if fit.centre is not None and method == "joint":
                estimate_point_height(xy, w, fit, cfg.row_spacing_mm, 50.0, camera)
            t0 = time.perf_counter()
            check = check_spacing(xy, w, [600.0, 100.0, 3000.0][case % 3],
                                  curvature_per_mm=[0.0, 1e-5, math.nan, 1e300][case % 4])
            if time.perf_counter() - t0 > 0.5:
                fails[("fit", "spacing check over 0.5 s", str(n))] += 1
            if check is not None and not all(math.isfinite(v) for v in (check.concentration, check.other,
                                                                          check.noise)):
                fails[("fit", "spacing check not finite", method)] += 1
        except Exception as exc:  # noqa: BLE001 - the point is to count them
            fails[("fit", type(exc).__name__, str(exc)[:90])] += 1


def fuzz_image_rows(rng: np.random.Generator, cases: int, fails: Counter) -> None:
    det = ImageRowDetector()
    for case in range(cases):
        w, h = int(rng.integers(8, 2000)), int(rng.integers(8, 1500))
        n, kind = int(rng.integers(0, 400)), case % 6
        if kind == 0:
            pts = rng.uniform(0, 1, (n, 2)) * [w, h]
        elif kind == 1:  # perspective rows
            vp, vh, sp = rng.uniform(-0.5, 1.5) * w, rng.uniform(-h, 0.5 * h), rng.uniform(0.02, 0.6) * w
            v, k = rng.uniform(max(vh, 0), h, n), rng.integers(-5, 6, n)
            pts = np.column_stack([vp + (k * sp + rng.normal(0, 3, n)) * (v - vh) / max(h - vh, 1), v])
        elif kind == 2:
            pts = rng.normal(0, 1, (n, 2)) * rng.choice([1, 1e3, 1e7]) + [w / 2, h / 2]
        elif kind == 3:  # rows across the image
            pts = np.column_stack([rng.uniform(0, w, n), rng.choice(np.linspace(0, h, 6), n)])
        elif kind == 4:
            pts = rng.uniform(0, 1, (n, 2)) * [w, h]
            if n:
                pts[rng.integers(0, n, max(1, n // 10))] = rng.choice([np.nan, np.inf, -np.inf])
        else:  # the mask path
            pts = None
        t0 = time.perf_counter()
        try:
            if pts is None:
                mask = [rng.random((h, w)) > 0.5, np.ones((h, w), bool), rng.random((h, w)).astype(np.float32) * 10,
                        np.where(rng.random((h, w)) > 0.9, np.nan, 1.0)][case % 4]
                rows = det(mask, warm_start=bool(case % 2))
            else:
                rows = det.from_points(pts, (w, h), weights=rng.uniform(0, 1, len(pts)), warm_start=bool(case % 2))
            if rows is not None and (rows.u_px.shape[0] != h or rows.u_px.shape[1] > 2049):
                fails[("image_rows", "u_px shape", str(rows.u_px.shape))] += 1
        except Exception as exc:  # noqa: BLE001
            fails[("image_rows", type(exc).__name__, str(exc)[:90])] += 1
        if time.perf_counter() - t0 > 2.0:
            fails[("image_rows", "slow", f"{w}x{h}")] += 1


def fuzz_classical(rng: np.random.Generator, cases: int, fails: Counter) -> None:
    for case in range(cases):
        h, w = (1, 1) if case % 10 == 0 else (int(rng.integers(1, 600)), int(rng.integers(1, 900)))
        green = np.zeros((h, w, 3), np.uint8)
        green[..., 1] = 255
        image = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8), np.zeros((h, w, 3), np.uint8),
                 np.full((h, w, 3), 255, np.uint8), green][case % 4]
        for scale in (1.0, 0.5, 0.01):
            try:
                ClassicalDetector(work_scale=scale).analyse(image)
            except Exception as exc:  # noqa: BLE001
                fails[(f"classical (work_scale {scale})", type(exc).__name__, str(exc)[:90])] += 1


def fuzz_filter(rng: np.random.Generator, cases: int, fails: Counter) -> None:
    fields = [f.name for f in dataclasses.fields(OffsetMeasurement)]
    good = OffsetMeasurement(20.0, 0.5, 0.8, 12, 3, 15.0, curvature_data_1pm=0.0005, curvature_data_std_1pm=0.001,
                             offset_std_mm=8.0, heading_std_deg=0.2, offset_heading_corr=-0.9)
    for case in range(cases):
        f = OffsetFilter(FilterConfig(adaptive=bool(case % 3)), row_spacing_mm=750.0, lever_arm_mm=-2000.0)
        t = 0.0
        for _ in range(30):
            t += float(rng.choice([1 / 30, 1 / 30, 0.0, -1.0, math.nan, 2.0, 1e6]))
            m = None
            if rng.random() > 0.2:
                changes = {}
                for name in rng.choice(fields, int(rng.integers(0, 4)), replace=False):
                    if isinstance(getattr(good, name), int):
                        continue
                    roll = rng.random()
                    changes[str(name)] = (float(rng.choice(EXTREME)) if roll < 0.4 else float(rng.normal(0, 100))
                                          if roll < 0.7 else float(rng.choice([-1, 1]) * 10 ** rng.uniform(-12, 12)))
                m = dataclasses.replace(good, **changes)
            try:
                out = f.step(t, m, speed_mps=[None, 0.0, 1.5, 1e6, math.nan][case % 5])
                if out.state != "lost" and not (math.isfinite(out.offset_mm) and math.isfinite(out.offset_std_mm)):
                    fails[("filter", "non-finite output", out.state)] += 1
                elif out.state != "lost" and abs(out.offset_mm) > 1e6:  # every measurement said ≤ 1 km
                    fails[("filter", "offset beyond 1 km", out.state)] += 1
                f.predicted()
                f.curvature_prior()
            except Exception as exc:  # noqa: BLE001
                fails[("filter", type(exc).__name__, str(exc)[:90])] += 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stages", nargs="+", choices=STAGES, default=list(STAGES))
    ap.add_argument("--cases", type=int, default=400, help="inputs per stage")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # overflow warnings from the extreme inputs are expected; exceptions are not
    fails: Counter = Counter()
    for stage in args.stages:
        t0 = time.perf_counter()
        before = sum(fails.values())
        globals()[f"fuzz_{stage}"](np.random.default_rng(args.seed), args.cases, fails)
        print(f"{stage}: {args.cases} cases, {sum(fails.values()) - before} failures, "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
    for key, count in fails.most_common():
        print(f"  {count} × {' | '.join(key)}")
    return 1 if fails else 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Where CRBD's CRDA is lost: the row model, the search, or the evidence itself?

For every CRBD image three sets of rows are scored with CRDA (``cropline.eval.crda``):

1. **family** — the ground truth projected into the detector's model family: ``c(v)`` least-squares fitted on the
   vanishing-point basis of :class:`cropline.rows.image_rows._Center` (``--terms`` terms, the horizon from the
   truth's own spacing line) and ``d(v)`` a polynomial of degree ``--spacing-degree``. The family's ceiling.
2. **polish from truth** — (1) handed to the detector's own polish (:func:`cropline.rows.image_rows._refine_joint`,
   the objective that every fit ends on: the agreement of the ExG mask's band profiles with the rows). If the
   evidence agreed with the annotation, the polish would stay where it starts; how far it moves is what the mask
   and the objective disagree with the annotators, whatever the search does.
3. **estimator** — the detector as shipped (``cropline.eval.crbd.detect_crbd_rows``), from no truth at all.

Each is reported by class (straight / curved), by half (even: the half the defaults were chosen on; odd: held
out), and for (2) also by the truth's row spacing, since CRDA's tolerance is 10 % of it: 1 px where the rows
are 10 px apart.

    python benchmarks/crbd_truth_start.py [--terms 4] [--spacing-degree 2] [--out runs/crbd_truth_start.json]

A probe of the method's internals (it calls private functions of ``cropline.rows.image_rows``), not an API.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from _report import emit_json

REPO = Path(__file__).resolve().parents[1]
CRBD = REPO / ".." / "shared" / "data" / "crbd"
#: Truth row-spacing ranges (px) the polished rows are scored in separately.
SPACING_BINS_PX = ((0.0, 10.0), (10.0, 30.0), (30.0, 60.0), (60.0, float("inf")))


def _center_basis(center, v: np.ndarray, terms: int) -> np.ndarray:
    """``_Center``'s basis continued past its four terms: ``x^j / m^(j−1)`` for ``j ≥ 2`` (``m`` its perspective
    factor) — the same functions for up to four terms, richer beyond."""
    from cropline.rows import image_rows as ir

    x = (center.v_ref - v) / center.scale
    m = np.maximum(1.0 - center.q * (center.v_ref - v), ir._MIN_PERSPECTIVE)
    cols = [np.ones_like(v), x] + [x ** j / m ** (j - 1) for j in range(2, terms)]
    return np.stack(cols[:terms], axis=1)


def _point_scores(c_px: np.ndarray, d_px: np.ndarray, truth) -> np.ndarray:
    """CRDA's per-image-row score (mean over the three rows) at the placement that maximises the image's CRDA."""
    from cropline.eval.crda import DEFAULT_ADJACENT_GT_ROWS, DEFAULT_SIGMA

    ours = np.stack([c_px - d_px, c_px, c_px + d_px], axis=1)
    half_span = DEFAULT_ADJACENT_GT_ROWS // 3
    best = np.zeros(len(c_px))
    for shift in range(-half_span, half_span + 1):
        z = (truth.row_u_px(np.arange(-1, 2) + shift) - ours) / (DEFAULT_SIGMA * truth.spacing_px[:, None])
        point = np.where(np.isnan(z), 0.0, np.maximum(1.0 - z * z, 0.0)).mean(axis=1)
        if point.mean() > best.mean():
            best = point
    return best


def run(folder: Path, terms: int, spacing_degree: int) -> dict:
    from cropline.detect.classical import vegetation_mask
    from cropline.eval.crbd import _fill_above, _read_image, detect_crbd_rows, list_crbd
    from cropline.eval.crda import crda, read_crp
    from cropline.rows import image_rows as ir

    detector = ir.ImageRowDetector()
    items = list_crbd(folder)
    # the estimator first, exactly as shipped
    estimator = []
    for item in items:
        rows = detect_crbd_rows(_read_image(item.image_path))
        truth = read_crp(item.gt_path)
        estimator.append(crda(_fill_above(rows.adjacent_u_px(3)), truth).value if rows is not None else 0.0)
    scores: dict[str, dict[str, list[float]]] = {}
    by_spacing: dict[str, list[tuple[float, float]]] = {}
    original_basis = ir._Center.basis
    if terms > 4:  # the polish evaluates c(v) through _Center.basis: continue it past its four terms
        ir._Center.basis = lambda self, v, n=None: _center_basis(self, np.asarray(v, np.float64), n or self.terms)
    try:
        for i, item in enumerate(items):
            truth = read_crp(item.gt_path)
            mask = vegetation_mask(_read_image(item.image_path))
            h, w = mask.shape
            bands = detector._bands(mask, (h, w))
            active = bands.mass >= detector.min_band_vegetation
            v = truth.rows_v + 0.5
            line = np.polyfit(v, truth.spacing_px, 1)
            q = float(line[0] / np.polyval(line, h))
            spacing = np.polyfit(v, truth.spacing_px, spacing_degree)
            center = ir._Center(np.zeros(terms), q, float(h), float(h))
            center = center.with_coef(np.linalg.lstsq(center.basis(v), truth.center_offset_px + w / 2, rcond=None)[0])
            used = active & (bands.v_band >= truth.first_row_v)
            key = f"{item.kind}_{'even' if i % 2 == 0 else 'odd'}"
            row = scores.setdefault(key, {"family": [], "polish_from_truth": [], "estimator": []})
            row["family"].append(float(_point_scores(center(v), np.polyval(spacing, v), truth).mean()))
            if used.any():
                domain = (float(bands.v_band[used].min() - bands.band / 2),
                          float(bands.v_band[used].max() + bands.band / 2))
                c1, d1 = ir._refine_joint(bands.centred, bands.u, bands.v_band, active, center, spacing, domain,
                                          spacing_degree, detector.polish_iterations)
                point = _point_scores(c1(v), np.polyval(d1, v), truth)
            else:
                point = np.zeros(len(v))
            row["polish_from_truth"].append(float(point.mean()))
            row["estimator"].append(estimator[i])
            for lo, hi in SPACING_BINS_PX:
                sel = (truth.spacing_px >= lo) & (truth.spacing_px < hi)
                if sel.any():
                    by_spacing.setdefault(f"{item.kind}_d_{lo:g}_{hi:g}px", []).append(
                        (float(point[sel].mean()), float(sel.mean())))
    finally:
        ir._Center.basis = original_basis
    return {"terms": terms, "spacing_degree": spacing_degree,
            "crda": {k: {name: float(np.mean(x)) for name, x in row.items()} | {"images": len(row["family"])}
                     for k, row in sorted(scores.items())},
            "polish_from_truth_by_truth_spacing": {
                k: {"images": len(x), "crda": float(np.mean([a for a, _ in x])),
                    "share_of_scored_rows": float(np.mean([b for _, b in x]))} for k, x in sorted(by_spacing.items())}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crbd", type=Path, default=CRBD, help="CRBD folder (default: ../shared/data/crbd).")
    parser.add_argument("--terms", type=int, default=4, help="Terms of c(v) (4: the detector's richest model).")
    parser.add_argument("--spacing-degree", type=int, default=2, help="Degree of d(v) (2: the detector's).")
    parser.add_argument("--out", type=Path, default=None, help="Write the results as JSON here.")
    args = parser.parse_args()
    if not args.crbd.is_dir():
        raise SystemExit(f"needs the CRBD folder: {args.crbd}")
    if not 2 <= args.terms <= 10 or not 1 <= args.spacing_degree <= 6:
        raise SystemExit("--terms must be 2 … 10 and --spacing-degree 1 … 6")
    emit_json(run(args.crbd, args.terms, args.spacing_degree), args.out)


if __name__ == "__main__":
    main()

"""Score a crop-row method on the Crop Row Benchmark Dataset (CRBD) with its CRDA metric.

A CRBD folder holds ``images/crop_row_NNN.{jpg,JPG}``, ``gt/crop_row_NNN.crp`` (ground truth),
``classification.txt`` (``name<TAB>straight|curved``) and, optionally, ``tmgem/crop_row_NNN.tmg`` (the dataset
authors' own results). Methods:

- ``"ours"``: :func:`cropline.detect.classical.vegetation_mask` (ExG + Otsu) →
  :class:`cropline.rows.image_rows.ImageRowDetector` → the three rows around row 0 (``k = −1, 0, 1``) in every
  image row; above the detector's horizon the highest row's ``u`` is held, so that every image row has a value
  (as ``CRDA.m`` requires). An image where no rows are found scores 0.
- ``"tmgem"``: the shipped ``.tmg`` files, scored by our CRDA — the reference to beat.

When the ``tmgem`` folder is there, every image is scored by TMGEM too, so one run gives both numbers side by side.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from tqdm import tqdm

from cropline.detect.classical import vegetation_mask
from cropline.errors import InputError
from cropline.eval.crda import CropRowGroundTruth, crda, read_crp, read_tmg, write_tmg
from cropline.fileio import atomic_dir
from cropline.rows.image_rows import ImageRowDetector, ImageRows

Method = Literal["ours", "tmgem"]
METHODS: tuple[str, ...] = ("ours", "tmgem")
#: Rows per image row that CRBD scores.
ROWS_SCORED = 3
#: The two interleaved halves of CRBD (by position in ``classification.txt``): the detector's defaults were tuned
#: on the even one; the odd one is the held-out check.
HALVES: tuple[str, ...] = ("even", "odd")
#: Annotated images are drawn this many times larger than CRBD's 320×240.
ANNOTATION_SCALE = 2


@dataclass(frozen=True)
class CrbdItem:
    """One benchmark image and its files. ``kind`` is ``"straight"`` or ``"curved"``."""

    name: str
    image_path: Path
    gt_path: Path
    tmg_path: Path | None
    kind: str


@dataclass(frozen=True)
class CrbdImageScore:
    """CRDA of one image. ``crda_tmgem`` is NaN without a ``tmgem`` folder; ``confidence`` is the method's own
    (NaN for TMGEM); ``seconds`` the method's time on the image."""

    name: str
    kind: str
    crda: float
    best_shift: int
    crda_tmgem: float
    confidence: float
    seconds: float


@dataclass(frozen=True)
class CrbdReport:
    """Scores of one method over a CRBD folder."""

    method: str
    scores: tuple[CrbdImageScore, ...]

    def mean(self, kind: str | None = None, *, tmgem: bool = False, half: str | None = None) -> float:
        """Mean CRDA over all images (``kind=None``) or one kind; ``tmgem=True`` for TMGEM's column; ``half``
        ``"even"`` or ``"odd"``: only the images at even (0, 2, …) or odd positions of ``classification.txt``."""
        values = [s.crda_tmgem if tmgem else s.crda for s in self._select(kind, half)]
        return float(np.mean(values)) if values else math.nan

    def count(self, kind: str | None = None, half: str | None = None) -> int:
        return len(self._select(kind, half))

    def _select(self, kind: str | None, half: str | None) -> list[CrbdImageScore]:
        if half not in (None, *HALVES):
            raise ValueError(f"half must be None, 'even' or 'odd', got {half!r}")
        start = {None: 0, "even": 0, "odd": 1}[half]
        step = 1 if half is None else 2
        return [s for s in self.scores[start::step] if kind is None or s.kind == kind]

    def summary(self) -> dict[str, float | int | str]:
        """The headline numbers, as plain values for JSON."""
        out: dict[str, float | int | str] = {"method": self.method, "images": self.count(),
                                              "straight_images": self.count("straight"),
                                              "curved_images": self.count("curved"),
                                              "crda_all": self.mean(), "crda_straight": self.mean("straight"),
                                              "crda_curved": self.mean("curved")}
        if any(math.isfinite(s.crda_tmgem) for s in self.scores):
            out.update(tmgem_crda_all=self.mean(tmgem=True), tmgem_crda_straight=self.mean("straight", tmgem=True),
                       tmgem_crda_curved=self.mean("curved", tmgem=True))
        for half in HALVES:
            for kind in ("straight", "curved", None):
                out[f"{half}_crda_{kind or 'all'}"] = self.mean(kind, half=half)
        return out


@dataclass(frozen=True)
class CrbdOptions:
    """How ``"ours"`` runs: the row detector, and the vegetation index / threshold of the mask."""

    rows: ImageRowDetector = field(default_factory=ImageRowDetector)
    index: str = "exg"
    threshold: str | float = "otsu"


def list_crbd(folder: str | Path) -> list[CrbdItem]:
    """The images of a CRBD folder with their ground truth, in ``classification.txt`` order."""
    root = Path(folder)
    if not root.is_dir():
        raise InputError("not a folder", path=root, hint="pass the CRBD folder holding images/, gt/, classification.txt")
    table = root / "classification.txt"
    if not table.is_file():
        raise InputError("no classification.txt in the CRBD folder", path=root,
                         hint="it lists each image as 'crop_row_NNN.jpg<TAB>straight|curved'")
    tmg_dir = root / "tmgem"
    items = []
    for number, line in enumerate(table.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        if len(parts) != 2 or parts[1] not in ("straight", "curved"):
            raise InputError(f"expected 'name straight|curved', got {line.strip()!r}", path=table, line=number)
        name, kind = parts
        stem = Path(name).stem
        image = root / "images" / name
        gt = root / "gt" / f"{stem}.crp"
        for path in (image, gt):
            if not path.is_file():
                raise InputError("listed in classification.txt but missing", path=path)
        tmg = tmg_dir / f"{stem}.tmg"
        items.append(CrbdItem(stem, image, gt, tmg if tmg.is_file() else None, kind))
    if not items:
        raise InputError("classification.txt lists no images", path=table)
    return items


def detect_crbd_rows(image_bgr: np.ndarray, options: CrbdOptions | None = None) -> ImageRows | None:
    """Our method on one image: vegetation mask → image-space rows (``None`` if none found).

    Every image is fitted on its own (``warm_start=False``): CRBD's images are unrelated, and one detector serves
    them all, so its tracking of video frames must not carry one image's rows into the next."""
    options = options or CrbdOptions()
    return options.rows(vegetation_mask(image_bgr, index=options.index, threshold=options.threshold),
                        warm_start=False)


def run_crbd(folder: str | Path, method: Method = "ours", *, options: CrbdOptions | None = None,
             out_dir: str | Path | None = None, annotate: int = 6, force: bool = False,
             progress: bool = True) -> CrbdReport:
    """Score ``method`` on every image of a CRBD folder; with ``out_dir``, write the results there.

    ``out_dir`` gets ``crda.csv`` (one line per image), ``summary.json``, ``annotated/*.png`` (``annotate``
    images spread from the best to the worst score: ground-truth rows red, the method's three rows green / row
    0 thick) and, for ``"ours"``, ``tmg/*.tmg`` in the dataset's own format for the official ``CRDA.m``.
    """
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}", field="--method")
    items = list_crbd(folder)
    if method == "tmgem" and any(it.tmg_path is None for it in items):
        missing = next(it for it in items if it.tmg_path is None)
        raise InputError("method tmgem needs the tmgem/ results of every image", path=missing.gt_path.parent.parent
                         / "tmgem" / f"{missing.name}.tmg")
    options = options or CrbdOptions()
    scores: list[CrbdImageScore] = []
    u_by_name: dict[str, np.ndarray] = {}
    for item in tqdm(items, desc=f"CRBD {method}", unit="img", disable=not progress):
        truth = read_crp(item.gt_path)
        start = time.perf_counter()
        confidence = math.nan
        if method == "ours":
            image = _read_image(item.image_path)
            rows = detect_crbd_rows(image, options)
            u = _fill_above(rows.adjacent_u_px(ROWS_SCORED)) if rows is not None else np.full(
                (truth.image_height_px, ROWS_SCORED), np.nan)
            confidence = rows.confidence if rows is not None else 0.0
        else:
            u = read_tmg(item.tmg_path)
        seconds = time.perf_counter() - start
        result = crda(u, truth)
        tm = crda(read_tmg(item.tmg_path), truth).value if item.tmg_path is not None else math.nan
        scores.append(CrbdImageScore(item.name, item.kind, result.value, result.best_shift, tm, confidence, seconds))
        u_by_name[item.name] = u
    report = CrbdReport(method, tuple(scores))
    if out_dir is not None:
        write_crbd_outputs(report, items, u_by_name, out_dir, annotate=annotate, force=force)
    return report


def write_crbd_outputs(report: CrbdReport, items: list[CrbdItem], u_by_name: dict[str, np.ndarray],
                       out_dir: str | Path, *, annotate: int, force: bool) -> None:
    """``crda.csv``, ``summary.json``, annotated PNGs and (for ours) ``.tmg`` files, written as one folder."""
    by_name = {it.name: it for it in items}
    with atomic_dir(out_dir, force=force) as tmp:
        with open(tmp / "crda.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(asdict(report.scores[0])))
            writer.writeheader()
            for s in report.scores:
                writer.writerow({k: (f"{v:.6f}" if isinstance(v, float) else v) for k, v in asdict(s).items()})
        (tmp / "summary.json").write_text(json.dumps(report.summary(), indent=2) + "\n")
        if report.method == "ours":
            for name, u in u_by_name.items():
                write_tmg(tmp / "tmg" / f"{name}.tmg", u)
        ranked = sorted(report.scores, key=lambda s: -s.crda)
        if annotate > 0 and ranked:
            picks = sorted({int(round(i)) for i in np.linspace(0, len(ranked) - 1, min(annotate, len(ranked)))})
            (tmp / "annotated").mkdir()
            for rank in picks:
                s = ranked[rank]
                item = by_name[s.name]
                image = draw_crbd(_read_image(item.image_path), read_crp(item.gt_path), u_by_name[s.name],
                                  f"{s.name} {report.method} CRDA {s.crda:.2f}")
                cv2.imwrite(str(tmp / "annotated" / f"{rank + 1:03d}_{s.name}.png"), image)


def draw_crbd(image_bgr: np.ndarray, truth: CropRowGroundTruth, u_px: np.ndarray, title: str,
              *, scale: int = ANNOTATION_SCALE) -> np.ndarray:
    """The image enlarged ``scale`` times, ground-truth rows in red, the method's rows in green (middle thick)."""
    big = cv2.resize(image_bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    width = image_bgr.shape[1]
    v = (truth.rows_v + 0.5) * scale
    for k in range(-4, 5):
        _polyline(big, truth.row_u_px(k) * scale, v, (40, 40, 230), 1, width * scale)
    v_all = (np.arange(len(u_px)) + 0.5) * scale
    mid = u_px.shape[1] // 2
    for j in range(u_px.shape[1]):
        _polyline(big, u_px[:, j] * scale, v_all, (60, 220, 60), 2 if j == mid else 1, width * scale)
    cv2.putText(big, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(big, title, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return big


def _fill_above(u_px: np.ndarray) -> np.ndarray:
    """CRBD wants a ``u`` in every image row: above our horizon (NaN) repeat the highest row we have.

    The official ``CRDA.m`` scores an image 0 if any point in the ground-truth range is NaN; a held value can still
    score, and it is what a tracker would keep doing.
    """
    out = u_px.copy()
    for j in range(out.shape[1]):
        finite = np.flatnonzero(np.isfinite(out[:, j]))
        if len(finite):
            out[:finite[0], j] = out[finite[0], j]
    return out


def _polyline(img: np.ndarray, u: np.ndarray, v: np.ndarray, colour: tuple[int, int, int], thickness: int,
              width: int) -> None:
    ok = np.isfinite(u) & (u >= 0) & (u < width)
    if ok.sum() >= 2:
        pts = np.column_stack((u[ok], v[ok])).round().astype(np.int32)
        cv2.polylines(img, [pts], False, colour, thickness, cv2.LINE_AA)


def _read_image(path: Path) -> np.ndarray:
    image = cv2.imread(str(path))
    if image is None:
        raise InputError("cannot read this image", path=path)
    return image

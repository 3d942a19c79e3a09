"""A training-free plant detector: vegetation index → threshold → morphology → connected components.

This is cropline's default detector when no weights are given, and the source of the vegetation mask that the
image-space row detector (:mod:`cropline.rows.image_rows`) works on.

Vegetation indices (all on the image's own colours; float32 ``(H, W)``, larger = greener):

- ``"exg"`` — excess green ``2g − r − b`` on chromaticity-normalised ``r, g, b = R, G, B / (R + G + B)``
  (Woebbecke et al. 1995); range ``[−1, 2]``, soil ≈ 0, seedlings ≈ 0.1 … 0.5;
- ``"exgr"`` — ``ExG − ExR`` with excess red ``ExR = 1.4 r − g`` (Meyer & Neto 2008); soil < 0, plants > 0;
- ``"hsv"`` — saturation (0 … 1) of the pixels whose hue lies in a green band; 0 elsewhere.

Dark pixels (``R + G + B`` below :attr:`ClassicalDetector.min_brightness`) have meaningless chromaticity and get
index 0 — so a black frame has no vegetation instead of noise.

Thresholds: ``"otsu"`` (default; on the index histogram), ``"adaptive"`` (local mean over a window a fixed fraction
of the image, for uneven light) or a number (a fixed threshold in index units, used as given unless ``min_index``
is also set). Otsu and adaptive thresholds are never below the index's ``min_index`` floor: Otsu always splits a
histogram in two, and on a frame of bare soil it would otherwise call the greener half of the soil "plants".

Merged blobs. In a forward view, touching plants along a row merge into one long component (common in the real
maize video and in CRBD). A row fitter needs *points along the row*, not one box whose centre sits wherever the
blob's mass happens to be. So a component whose length ``L`` along its major axis exceeds ``split_length_ratio``
times its piece length ``p = max(thickness, plant_size_px)`` (``thickness = area / L``, the mean width of a
strip) is cut, along that axis, into ``round(L / p)`` consecutive pieces; each piece becomes one detection, and
the pieces' centres follow the component's skeleton (curved rows included). ``plant_size_px`` is by default the
area-weighted median size of the compact components in the same image (the size of the component a typical
plant pixel is in, so that a crowd of soil specks does not shrink it; no one component outweighs the others), and
each component is cut at the size expected at its image row (:func:`_sizes_with_perspective`: near plants are
larger than far ones), so a thin row of seedlings is cut into
plant-sized pieces, and a thick row into pieces about as long as it is wide. A wide mat (the far field where
rows blur together, a grass verge) is not elongated, so it stays one component and, being larger than
``max_area_frac`` of the image, is dropped — as is any piece that large; a piece much wider across the axis than
it is long (``max_piece_aspect``) is a slice through a mat, and is dropped too. Pieces smaller than the minimum
area are dropped.

Confidence of a detection, in ``[0, 1]``: ``greenness × size``, with ``greenness = clip((mean index − threshold) /
contrast_scale, 0, 1)`` (how far above the threshold the component is, ``contrast_scale`` in index units) and
``size = min(1, area / (size_saturation × min_area))`` (specks near the minimum area are less trustworthy).

Speed (issue 15, "real time on a small CPU"). The detector gives the same detections as the straightforward
implementation (NumPy float arithmetic per pixel, ``np.percentile`` + ``np.histogram``, a pixel list per component
cut piece by piece; kept in ``benchmarks/_classical_reference.py``), several times faster on one core: every
per-pixel step is an OpenCV pass over uint8/float32 planes, and every per-component step works on the mask's
horizontal runs, for all components at once (see :func:`vegetation_index`, :func:`otsu_threshold` and
:meth:`ClassicalDetector.analyse` for how each stays exact). ``benchmarks/classical_speed.py`` times both, stage
by stage, and checks that they agree. ``work_scale < 1`` is a further, opt-in trade (different detections).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np

from cropline.detect.base import Detections
from cropline.detect.workspace import work_buffer
from cropline.errors import InputError

VegetationIndex = Literal["exg", "exgr", "hsv"]
ThresholdMethod = Literal["otsu", "adaptive"]

INDICES: tuple[str, ...] = ("exg", "exgr", "hsv")
THRESHOLDS: tuple[str, ...] = ("otsu", "adaptive")

#: Per-index floor under any threshold (index units): about the greenest bare soil or straw seen in CRBD and the
#: real maize video (ExG of soil 0.0 … 0.05, plants 0.1 … 0.5; ExGR of soil −0.3 … −0.1).
DEFAULT_MIN_INDEX: dict[str, float] = {"exg": 0.05, "exgr": 0.0, "hsv": 0.15}
#: Per-index span above the threshold that counts as fully confident greenness (index units).
DEFAULT_CONTRAST_SCALE: dict[str, float] = {"exg": 0.2, "exgr": 0.3, "hsv": 0.4}
#: OpenCV hue (0 … 180) band taken as green for the ``"hsv"`` index: yellow-green to cyan-green.
HSV_GREEN_HUE = (30, 90)
#: Bins of the histogram Otsu runs on.
OTSU_BINS = 256
#: Percentiles spanning Otsu's histogram (a few extreme pixels must not squash it).
OTSU_PERCENTILES = (0.1, 99.9)
#: The plant size that follows the perspective (:func:`_sizes_with_perspective`): at least this many compact
#: components in each half, and within this range of the median size. Chosen on the tuning cameras' rendered drives
#: (``benchmarks/rows_curved.py``; with the least-squares line first tried, 0.5–2, 0.33–3 and 0.7–1.5 scored alike).
PLANT_SIZE_MIN_COMPONENTS = 4
PLANT_SIZE_RANGE = (0.5, 2.0)


@dataclass(frozen=True)
class PlantComponents:
    """Intermediate result of :meth:`ClassicalDetector.analyse`, kept for drawing and debugging.

    Attributes:
        mask: shape ``(H, W)`` bool, the cleaned vegetation mask (with a ``work_mask``, upsampled from it when first
            asked for: the ground-plane pipeline never asks, and that upsampling was 0.1 ms of a 6.5 ms frame).
        threshold: the index threshold used (index units; for ``"adaptive"``, the floor under the local means).
        plant_size_px: the plant length used to split long components, pixels.
        detections: the detections (pieces of split components included).
        split: shape ``(N,)`` bool, True where a detection is a piece of a longer component.
        work_mask: with ``work_scale < 1``, the mask at the working resolution (``mask`` is it upsampled): the
            plant points are measured on it (:func:`cropline.rows.points.mask_points_uv`'s ``mask_scale``), a
            quarter of the pixels at 0.5; ``None`` at full resolution.
        work_scale_uv: the working resolution's scale, ``work_mask`` pixels per input pixel across and down
            (they differ by the rounding of the working size).
    """

    full_mask: np.ndarray | None
    threshold: float
    plant_size_px: float
    detections: Detections
    split: np.ndarray
    work_mask: np.ndarray | None = None
    work_scale_uv: tuple[float, float] = (1.0, 1.0)
    image_hw: tuple[int, int] | None = None  # the input's size, for the upsampled ``mask`` (``full_mask`` None)

    @functools.cached_property
    def mask(self) -> np.ndarray:
        if self.full_mask is not None:
            return self.full_mask
        h, w = self.image_hw
        return cv2.resize(self.work_mask.view(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST).view(bool)

    def point_mask(self) -> tuple[np.ndarray, tuple[float, float]]:
        """``(mask, scale_uv)`` to measure plant points on: the working-resolution mask when there is one."""
        return (self.mask, (1.0, 1.0)) if self.work_mask is None else (self.work_mask, self.work_scale_uv)


def vegetation_index(image_bgr: np.ndarray, index: VegetationIndex = "exg", *, min_brightness: float = 30.0) -> np.ndarray:
    """Per-pixel vegetation index, float32 ``(H, W)``; see the module docstring for each index's range.

    ``"exg"`` and ``"exgr"`` are computed with OpenCV's per-channel float32 arithmetic in exactly the order (and
    so with exactly the rounding) of the plain NumPy formula ``2 g − r − b``, ``r, g, b = R, G, B / (R + G + B)``:
    the values are bit-identical to it (which matters: Otsu's threshold lands on index values, and a 1-ulp change
    of every pixel moves it and flips mask pixels), only several times faster — a few passes over uint8/uint16
    planes and float32 results instead of NumPy's float32 copy of the image, strided channel views and
    temporaries, in strips of rows small enough that those planes stay in the cache. ``2g − r`` is one rounding
    either way, so ``cv2.addWeighted`` may compute it.

    Args:
        image_bgr: ``(H, W, 3)`` uint8 BGR image.
        index: ``"exg"``, ``"exgr"`` or ``"hsv"``.
        min_brightness: pixels with ``R + G + B`` below this (0 … 765) get index 0.
    """
    image = _check_image(image_bgr)
    if index not in INDICES:
        raise InputError(f"unknown vegetation index {index!r}; expected one of {', '.join(INDICES)}", field="index")
    if index == "hsv":
        total = image.astype(np.float32).sum(axis=2)
        dark = total < min_brightness
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        hue = hsv[..., 0]
        green = (hue >= HSV_GREEN_HUE[0]) & (hue <= HSV_GREEN_HUE[1]) & ~dark
        return np.where(green, hsv[..., 1].astype(np.float32) / 255.0, np.float32(0.0))
    return _exg_into(image, index, min_brightness, np.empty(image.shape[:2], np.float32))


def _exg_into(image: np.ndarray, index: VegetationIndex, min_brightness: float, value: np.ndarray) -> np.ndarray:
    """``"exg"``/``"exgr"`` of a checked image into ``value`` (float32 ``(H, W)``); returns ``value``."""
    h, w = image.shape[:2]
    rows = max(1, _STRIP_PX // w)
    for top in range(0, h, rows):  # in strips, so that every plane below stays in the cache (the same values)
        _index_strip(image[top:top + rows], index, min_brightness, value[top:top + rows])
    return value


#: Pixels per strip of :func:`vegetation_index`: its dozen per-pixel planes stay in the cache. Over whole 640×480
#: frames the same passes (index and Otsu together) took 2.2× as long on a busy 2-core machine.
_STRIP_PX = 32768


def _index_strip(image: np.ndarray, index: VegetationIndex, min_brightness: float, out: np.ndarray) -> None:
    """``"exg"``/``"exgr"`` of a strip of the image into ``out`` (float32, the strip's shape)."""
    b, g, r = cv2.split(image)
    total = cv2.add(cv2.add(b, g, dtype=cv2.CV_16U), r, dtype=cv2.CV_32F)  # exact: sums of three integers
    darkest = cv2.minMaxLoc(total)[0]
    # dark pixels get 0 below; a zero total must not divide (the value is discarded)
    safe = cv2.max(total, 1.0) if darkest < 1.0 else total
    bn, gn, rn = (cv2.divide(c, safe, dtype=cv2.CV_32F) for c in (b, g, r))
    cv2.subtract(cv2.addWeighted(gn, 2.0, rn, -1.0, 0.0), bn, dst=out)  # (2g − r) − b, rounded as NumPy does
    if index == "exgr":
        out -= 1.4 * rn - gn
    if darkest < np.float32(min_brightness):
        out[total < np.float32(min_brightness)] = 0.0


def otsu_threshold(values: np.ndarray, *, bins: int = OTSU_BINS) -> float:
    """Otsu's threshold of a float array (any shape): the split maximising the between-class variance.

    The histogram spans the 0.1 … 99.9 percentiles, so a few extreme pixels do not squash it.

    A float32 array (a vegetation index) takes a fast path that gives the same threshold as the plain NumPy
    computation (``np.percentile`` + ``np.histogram`` in float64, kept for other inputs and as a fallback)
    without sorting the image or histogramming it in float64: the percentiles are *exact* order statistics,
    read from the two tails of the image only (a strided sample says where the tails start; one OpenCV pass
    collects the pixels beyond; a partition of those few finds the ranks); the 256-bin histogram is an 8-bit
    quantisation on ``[lo, hi]`` (one OpenCV pass) whose end bins lose the pixels outside the range, counted
    exactly from the tails. The quantisation is float32 arithmetic, so a pixel within about 1e-5 of a bin width
    from a bin edge may land in the neighbouring bin; that moves Otsu's argmax only when two splits tie to that
    precision (not seen on the benchmark frames: identical thresholds on all of them).
    """
    arr = np.asarray(values)
    if arr.dtype == np.float32 and 16 <= arr.size < 2**31 and bins == 256:
        img = arr if arr.ndim == 2 else np.ascontiguousarray(arr).reshape(1, -1)
        fast = _otsu_float32(img) if cv2.checkRange(img) else None  # NaN or inf: NumPy's answer
        if fast is not None:
            return fast
    return _otsu_reference(arr, bins)


def _otsu_reference(values: np.ndarray, bins: int) -> float:
    """The plain NumPy Otsu threshold (float64 percentiles and histogram); see :func:`otsu_threshold`."""
    flat = np.asarray(values, dtype=np.float64).reshape(-1)
    lo, hi = np.percentile(flat, OTSU_PERCENTILES)
    if not hi > lo:
        return float(hi)
    counts, edges = np.histogram(flat, bins=bins, range=(lo, hi))
    return _otsu_split(counts.astype(np.float64), edges)


def _otsu_split(counts: np.ndarray, edges: np.ndarray) -> float:
    """Otsu's split of a histogram (``counts`` float64, ``edges`` its ``len(counts) + 1`` bin edges)."""
    centres = (edges[:-1] + edges[1:]) / 2
    w0 = np.cumsum(counts)
    w1 = w0[-1] - w0
    m0 = np.cumsum(counts * centres)
    mu0 = m0 / np.maximum(w0, 1)
    mu1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mu0 - mu1) ** 2
    return float(edges[int(np.argmax(between)) + 1])


#: Tail fractions (of a strided sample) collected around the two percentiles: wide enough that the full image's
#: tail holds the percentile's order statistics (checked; else a wider try, then NumPy).
_TAIL_FRACTIONS = (0.006, 0.05)


def _otsu_float32(img: np.ndarray) -> float | None:
    """Fast path of :func:`otsu_threshold` (256 bins) for a finite 2-D float32 array; ``None`` where it cannot be
    sure (a tail that misses its order statistic, a range too narrow for float32 bins): use NumPy then."""
    n = img.size
    quantiles = np.true_divide(np.asarray(OTSU_PERCENTILES), 100)
    virtual = (n - 1) * quantiles  # np.percentile's "linear" method, bit for bit
    previous = np.floor(virtual)
    gamma = virtual - previous
    r0 = min(int(previous[0]), n - 1)
    r2 = min(int(previous[1]), n - 1)
    ranks = (r0, min(r0 + 1, n - 1), r2, min(r2 + 1, n - 1))
    step = max(1, math.isqrt(n // 8192))
    sample = img[::step, ::step].ravel()
    picks = sorted({min(len(sample) - 1, int(f * len(sample)) + 2) for f in _TAIL_FRACTIONS})
    picks = sorted({*picks, *(len(sample) - 1 - k for k in picks)})
    sample = np.partition(sample, picks)
    for frac in _TAIL_FRACTIONS:
        k = min(len(sample) - 1, int(frac * len(sample)) + 2)
        low_edge, high_edge = sample[k], sample[len(sample) - 1 - k]
        if not low_edge < high_edge:
            return None
        tails = _tails(img, low_edge, high_edge)
        if tails is None:
            return None
        low, high = tails
        n_high = len(high)
        if ranks[1] < len(low) and ranks[2] >= n - n_high:
            break
    else:
        return None
    a0, a1 = np.partition(low, ranks[:2])[list(ranks[:2])].astype(np.float64)
    h0, h1 = np.partition(high, [ranks[2] - (n - n_high), ranks[3] - (n - n_high)])[
        [ranks[2] - (n - n_high), ranks[3] - (n - n_high)]].astype(np.float64)
    lo, hi = _lerp(float(a0), float(a1), float(gamma[0])), _lerp(float(h0), float(h1), float(gamma[1]))
    if not hi > lo:
        return float(hi)
    t = 256 / (hi - lo)
    if abs(lo) * t > 1024:  # float32 x = v·t − lo·t would cancel badly: too narrow a range for this path
        return None
    # round(x − 0.5) = floor(x), the bin index; pixels outside [lo, hi] saturate into the end bins
    q = cv2.addWeighted(img, t, img, 0.0, -lo * t - 0.5, dtype=cv2.CV_8U)
    counts = cv2.calcHist([q], [0], None, [256], [0, 256]).ravel().astype(np.float64)
    counts[0] -= np.count_nonzero(low.astype(np.float64) < lo)  # float64 comparisons, as np.histogram's
    counts[-1] -= np.count_nonzero(high.astype(np.float64) > hi)
    if counts[0] < 0 or counts[-1] < 0:
        return None
    return _otsu_split(counts, np.linspace(lo, hi, 257))  # np.histogram's edges


def _tails(img: np.ndarray, low_edge: np.float32, high_edge: np.float32) -> tuple[np.ndarray, np.ndarray] | None:
    """The values ``<= low_edge`` and ``>= high_edge`` of a float32 image, in raster order (two NumPy masks:
    a third of the time of OpenCV's inRange + findNonZero + gather on a 320×240 index)."""
    flat = img.reshape(-1)
    low, high = flat[flat <= low_edge], flat[flat >= high_edge]
    if len(low) == 0 and len(high) == 0:
        return None
    return low, high


def _lerp(a: float, b: float, t: float) -> float:
    """NumPy's percentile interpolation (``numpy.lib._function_base_impl._lerp``) for float64 scalars."""
    diff = b - a
    return b - diff * (1 - t) if t >= 0.5 else a + diff * t


def vegetation_mask(
    image_bgr: np.ndarray,
    index: VegetationIndex = "exg",
    threshold: ThresholdMethod | float = "otsu",
    *,
    min_index: float | None = None,
    adaptive_window_frac: float = 0.1,
    open_px: int | None = None,
    close_px: int | None = None,
) -> np.ndarray:
    """Binary vegetation mask, bool ``(H, W)``: True where the pixel is plant.

    Args:
        image_bgr: ``(H, W, 3)`` uint8 BGR image.
        index: vegetation index, see :func:`vegetation_index`.
        threshold: ``"otsu"``, ``"adaptive"``, or a number (a fixed threshold in index units).
        min_index: floor under the threshold; ``None`` = the index's default (:data:`DEFAULT_MIN_INDEX`).
        adaptive_window_frac: for ``"adaptive"``, the window side as a fraction of ``min(H, W)``.
        open_px, close_px: morphology kernel sizes (opening removes specks, closing fills leaf gaps);
            ``None`` = relative to the image size (see :func:`default_morphology_px`); 0 or 1 = none.
    """
    return _segment(image_bgr, index, threshold, min_index, adaptive_window_frac, open_px, close_px)[0].view(bool)


def default_morphology_px(image_shape: tuple[int, ...]) -> tuple[int, int]:
    """Default (open, close) kernel sizes: about 0.3 % and 0.8 % of the image's shorter side, odd.

    At 240 px that is (1, 3) — no opening, tiny closing, since CRBD seedlings are a few pixels wide; at 1080 px
    it is (3, 9).
    """
    short = min(image_shape[:2])
    return _odd(0.003 * short), _odd(0.008 * short)


@dataclass(frozen=True)
class ClassicalDetector:
    """Training-free plant detector implementing :class:`cropline.detect.base.Detector`.

    Attributes:
        index, threshold, min_index, adaptive_window_frac, open_px, close_px: see :func:`vegetation_mask`.
        min_brightness: see :func:`vegetation_index`.
        min_area_frac: components smaller than this fraction of the image area are dropped (at least
            ``min_area_px_floor`` pixels).
        max_area_frac: compact components larger than this fraction of the image area are dropped.
        split_length_ratio: components longer than this many piece lengths are split (see the module docstring).
        max_piece_aspect: a piece wider, across the component's major axis, than this many piece lengths is a
            slice through a mat rather than a piece of a row, and is dropped.
        plant_size_px: plant length for splitting, pixels, for the whole image; ``None`` = from the compact
            components: their area-weighted median size, followed along the image rows by the perspective.
        contrast_scale: greenness span for the confidence; ``None`` = the index's default.
        size_saturation: area, in multiples of the minimum area, at which the size factor reaches 1.
        min_confidence: detections below this confidence are dropped: specks of sensor noise a hair above the
            threshold (bare soil under Otsu's floor scores below 0.03; faint CRBD seedlings 0.03 … 0.1).
        work_scale: process a copy of the image resized by this factor (``0 < work_scale <= 1``, area
            interpolation) and map the results back — boxes scaled up, the mask upsampled (nearest) to the
            input's size. ``0.5`` does about a quarter of the pixel work; it is an opt-in trade for small CPUs,
            not the default, since the detections are no longer those of the full image: plants smaller than
            ``min_area_px_floor`` working pixels vanish, boxes snap to ``1 / work_scale`` pixel steps and
            merge or split differently (see ``benchmarks/classical_speed.py`` for its speed, and the offsets
            it gives, on the benchmark drives).
    """

    index: VegetationIndex = "exg"
    threshold: ThresholdMethod | float = "otsu"
    min_index: float | None = None
    adaptive_window_frac: float = 0.1
    open_px: int | None = None
    close_px: int | None = None
    min_brightness: float = 30.0
    min_area_frac: float = 2e-5
    min_area_px_floor: int = 4
    max_area_frac: float = 0.05
    split_length_ratio: float = 2.5
    max_piece_aspect: float = 3.0
    plant_size_px: float | None = None
    contrast_scale: float | None = None
    size_saturation: float = 4.0
    min_confidence: float = 0.03
    names: tuple[str, ...] = ("maize",)
    work_scale: float = 1.0

    def __post_init__(self) -> None:
        if self.index not in INDICES:
            raise InputError(f"unknown vegetation index {self.index!r}; expected one of {', '.join(INDICES)}",
                             field="index")
        if isinstance(self.threshold, str) and self.threshold not in THRESHOLDS:
            raise InputError(f"unknown threshold {self.threshold!r}; expected one of {', '.join(THRESHOLDS)} or a "
                             "number", field="threshold")
        if not 0 <= self.min_area_frac < self.max_area_frac <= 1:
            raise InputError(f"need 0 <= min_area_frac < max_area_frac <= 1, got {self.min_area_frac}, "
                             f"{self.max_area_frac}", field="min_area_frac")
        if not 0 < self.work_scale <= 1:
            raise InputError(f"work_scale must be in (0, 1], got {self.work_scale}", field="work_scale")
        if self.split_length_ratio <= 1:
            raise InputError(f"split_length_ratio must exceed 1, got {self.split_length_ratio}",
                             field="split_length_ratio")

    def __call__(self, image_bgr: np.ndarray) -> Detections:
        return self.analyse(image_bgr).detections

    def mask(self, image_bgr: np.ndarray) -> np.ndarray:
        """The cleaned vegetation mask this detector works on, bool ``(H, W)``."""
        return self._mask(image_bgr)[0].view(bool)

    def analyse(self, image_bgr: np.ndarray) -> PlantComponents:
        """Detections plus the mask, threshold and split flags behind them.

        No Python loop over components or pieces, and almost no per-pixel work: the mask is read once into its
        horizontal runs (about a tenth as many as its pixels), and every per-component quantity comes from them,
        for all components at once — areas and boxes, centroids and second moments (closed-form sums over each
        run, exact integers, so the centroid is bit-identical to the mean of the pixel coordinates), the major
        axis in closed form, the extent along it from the runs' end pixels (the projection is monotonic along a
        run), only for components whose box allows them to be elongated at all; per-piece boxes and sums from
        the runs of split components, each cut at the column where a piece boundary crosses it; the mean
        index per detection from an integral image. Result: the same detections as cutting each component's
        pixel list (the previous implementation), several times faster.
        """
        if self.work_scale < 1:
            return self._analyse_scaled(image_bgr)
        mask_u8, thr, index_img = self._mask(image_bgr)
        mask = mask_u8.view(bool)
        h, w = mask.shape
        min_area = max(self.min_area_px_floor, self.min_area_frac * h * w)
        max_area = self.max_area_frac * h * w
        empty = PlantComponents(mask, thr, float("nan"), Detections.empty(self.names), np.zeros(0, bool))
        n_labels, labels = cv2.connectedComponents(mask_u8, labels=work_buffer("labels", (h, w), np.int32),
                                                   connectivity=8, ltype=cv2.CV_32S)
        runs = _Runs.of(mask_u8, labels)
        if runs is None:
            return empty
        comps = _Components(runs, n_labels)
        keep = np.flatnonzero(comps.area >= min_area)  # label ids, ascending
        if len(keep) == 0:
            return empty
        area = comps.area[keep]
        length, cand = comps.lengths(keep, self.split_length_ratio)
        thickness = area / length  # mean width of a strip of that length and area
        elongated = cand & (length > self.split_length_ratio * thickness)
        if self.plant_size_px is None:
            sizes = np.maximum(comps.right[keep] - comps.left[keep], comps.bottom[keep] - comps.top[keep]) + 1.0
            compact = ~elongated if (~elongated).any() else np.ones(len(keep), bool)
            # area-weighted: the size of the component a typical vegetation pixel is in, so that a crowd of
            # soil specks does not make the plants look long; but no component outweighs all the others together,
            # so that one cluster of merged plants cannot decide it alone (sizes are >= 1 px)
            plant_size = _weighted_median(sizes[compact], _capped(area[compact]))
            v = comps.centre_v[keep]
            size_px = _sizes_with_perspective(sizes[compact], v[compact], area[compact], v, plant_size)
        else:
            plant_size = max(self.plant_size_px, 1.0)
            size_px = np.full(len(keep), plant_size)
        piece_px = np.maximum(thickness, size_px)
        split = elongated & (length > self.split_length_ratio * piece_px)
        n_pieces = np.where(split, np.maximum(1, np.rint(length / piece_px)).astype(np.int64), 1)
        integral = cv2.integral(index_img, sum=work_buffer("integral", (h + 1, w + 1), np.float64),
                                sdepth=cv2.CV_64F)
        units = comps.units(keep, split, n_pieces, length, integral)
        ok = (units.count >= min_area) & (units.count <= max_area)
        ok &= ~units.split | (units.across <= self.max_piece_aspect * np.repeat(piece_px, n_pieces))
        contrast = self.contrast_scale or DEFAULT_CONTRAST_SCALE[self.index]
        with np.errstate(invalid="ignore", divide="ignore"):
            mean_index = units.index_sum / units.count
        greenness = np.clip((mean_index - thr) / contrast, 0.0, 1.0)
        size = np.minimum(1.0, units.count / (self.size_saturation * min_area))
        conf = greenness * size
        ok &= conf >= self.min_confidence
        if not ok.any():
            return PlantComponents(mask, thr, plant_size, Detections.empty(self.names), np.zeros(0, bool))
        det = Detections(units.xyxy[ok], conf[ok], np.zeros(int(ok.sum()), np.int64), self.names)
        return PlantComponents(mask, thr, plant_size, det, units.split[ok])

    def _analyse_scaled(self, image_bgr: np.ndarray) -> PlantComponents:
        """:meth:`analyse` at ``work_scale``, mapped back to the input image."""
        image = _check_image(image_bgr)
        h, w = image.shape[:2]
        s = self.work_scale
        size = (max(1, round(w * s)), max(1, round(h * s)))
        small = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        full = replace(self, work_scale=1.0,
                       plant_size_px=None if self.plant_size_px is None else self.plant_size_px * s,
                       open_px=None if self.open_px is None else max(1, round(self.open_px * s)),
                       close_px=None if self.close_px is None else max(1, round(self.close_px * s)))
        comp = full.analyse(small)
        sx, sy = w / size[0], h / size[1]
        det = comp.detections
        boxes = det.xyxy_px * np.array([sx, sy, sx, sy])
        return PlantComponents(None, comp.threshold, comp.plant_size_px * max(sx, sy),
                               Detections(boxes, det.confidence, det.class_id, det.names), comp.split,
                               work_mask=comp.mask, work_scale_uv=(size[0] / w, size[1] / h), image_hw=(h, w))

    def _mask(self, image_bgr: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        if self.work_scale < 1:
            return self._analyse_scaled(image_bgr).mask.view(np.uint8), math.nan, np.zeros(0)
        return _segment(image_bgr, self.index, self.threshold, self.min_index, self.adaptive_window_frac,
                        self.open_px, self.close_px, self.min_brightness)


@dataclass(frozen=True)
class _Runs:
    """Horizontal runs of a binary mask: row ``v``, columns ``a`` … ``b − 1``, component label ``lab``; ``(R,)``
    int64 each, in raster order. A run lies in one 8-connected component, so one label read per run suffices."""

    v: np.ndarray
    a: np.ndarray
    b: np.ndarray
    lab: np.ndarray

    @classmethod
    def of(cls, mask_u8: np.ndarray, labels: np.ndarray) -> _Runs | None:
        """The runs of ``mask_u8`` (uint8, nonzero = set) labelled from ``labels``; ``None`` for an empty mask."""
        h, w = mask_u8.shape
        padded = cv2.copyMakeBorder(mask_u8, 0, 0, 1, 1, cv2.BORDER_CONSTANT, value=0)
        # a change between neighbours: every row starts and ends at 0, so changes pair up as (start, end)
        change = cv2.compare(padded[:, 1:], padded[:, :-1], cv2.CMP_NE)
        xy = cv2.findNonZero(change)
        if xy is None or len(xy) == 0:  # OpenCV 4 says None, 5 an empty array
            return None
        xy = xy.reshape(-1, 2).astype(np.int64)
        v, a, b = xy[0::2, 1], xy[0::2, 0], xy[1::2, 0]
        return cls(v, a, b, labels.reshape(-1)[v * w + a].astype(np.int64))

    def sums(self, integral: np.ndarray, v: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Sums over row segments ``v, a … b − 1`` of the image whose (float64) integral image is given."""
        flat, stride = integral.reshape(-1), integral.shape[1]
        top = v * stride
        bottom = top + stride
        return (flat[bottom + b] - flat[top + b]) - (flat[bottom + a] - flat[top + a])


@dataclass(frozen=True)
class _Units:
    """Detection candidates (whole components and pieces of split ones) in output order, as parallel arrays."""

    count: np.ndarray  # (U,) pixels
    xyxy: np.ndarray  # (U, 4) box, float64
    index_sum: np.ndarray  # (U,) sum of the vegetation index over the pixels
    split: np.ndarray  # (U,) bool, a piece of a split component
    across: np.ndarray  # (U,) extent across the major axis (pieces only; 0 elsewhere)


class _Components:
    """Per-component geometry of all components at once, from the mask's runs (see
    :meth:`ClassicalDetector.analyse`); arrays indexed by label."""

    def __init__(self, runs: _Runs, n_labels: int) -> None:
        self.runs = runs
        self.n_labels = n_labels
        lab, v, a, b = runs.lab, runs.v, runs.a, runs.b
        n = b - a
        big = np.iinfo(np.int64).max
        self.left, self.top = np.full(n_labels, big), np.full(n_labels, big)
        self.right, self.bottom = np.full(n_labels, -1), np.full(n_labels, -1)
        np.minimum.at(self.left, lab, a)
        np.maximum.at(self.right, lab, b - 1)
        np.minimum.at(self.top, lab, v)
        np.maximum.at(self.bottom, lab, v)
        # raw moments per run in closed form (sums of consecutive integers and their squares), exact in int64
        su = n * (a + b - 1) // 2
        suu = _sum_squares_to(b - 1) - _sum_squares_to(a - 1)

        def per_label(x: np.ndarray) -> np.ndarray:
            return np.bincount(lab, weights=x, minlength=n_labels).astype(np.int64)  # exact below 2**53

        cnt, sv, su, svv, suu, suv = (per_label(x) for x in (n, v * n, su, v * v * n, suu, v * su))
        self.area = cnt.astype(np.float64)
        nf = np.maximum(cnt, 1).astype(np.float64)
        self.centre_v, self.centre_u = sv / nf, su / nf  # = the mean of the pixel coordinates, bit for bit
        # n² × covariance, exact in int64; its main eigenvector in closed form
        cvv, cuu, cvu = cnt * svv - sv * sv, cnt * suu - su * su, cnt * suv - sv * su
        angle = 0.5 * np.arctan2((2 * cvu).astype(np.float64), (cvv - cuu).astype(np.float64))
        self.axis_v, self.axis_u = np.cos(angle), np.sin(angle)
        # set by lengths(): the runs of the possibly elongated components and their end pixels' projections
        self._cand_runs = np.zeros(0, np.int64)
        self._t_ends = (np.zeros(0), np.zeros(0))
        self._tmin = np.zeros(n_labels)

    def _along(self, lab: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Projection of pixels onto their component's major axis (through its centroid)."""
        return (v - self.centre_v[lab]) * self.axis_v[lab] + (u - self.centre_u[lab]) * self.axis_u[lab]

    def lengths(self, keep: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
        """Extent along the major axis of each kept component (``(K,)`` px), and which were measured exactly.

        A component can only be elongated (``L² > ratio × area``) if its bounding box, projected onto the axis,
        is long enough; for the others (most plants) the bound itself stands in, as it never makes them elongated
        or split, and the projection is skipped.
        """
        av, au = self.axis_v[keep], self.axis_u[keep]
        height, width = self.bottom[keep] - self.top[keep], self.right[keep] - self.left[keep]
        bound = height * np.abs(av) + width * np.abs(au) + 1.0
        cand = bound * bound * (1 + 1e-9) > ratio * self.area[keep]
        length = bound.copy()
        if not cand.any():
            return length, cand
        is_cand = np.zeros(self.n_labels, bool)
        is_cand[keep[cand]] = True
        r = self.runs
        idx = np.flatnonzero(is_cand[r.lab])
        lab, v = r.lab[idx], r.v[idx]
        ta, tb = self._along(lab, v, r.a[idx]), self._along(lab, v, r.b[idx] - 1)
        tmin = np.full(self.n_labels, np.inf)
        tmax = np.full(self.n_labels, -np.inf)
        np.minimum.at(tmin, lab, np.minimum(ta, tb))
        np.maximum.at(tmax, lab, np.maximum(ta, tb))
        self._cand_runs, self._t_ends, self._tmin = idx, (ta, tb), tmin
        ids = keep[cand]
        length[cand] = tmax[ids] - tmin[ids] + 1.0
        return length, cand

    def units(self, keep: np.ndarray, split: np.ndarray, n_pieces: np.ndarray, length: np.ndarray,
              integral: np.ndarray) -> _Units:
        """Whole components and the pieces of the split ones, in label order (pieces in order along the axis)."""
        r = self.runs
        first = np.zeros(len(keep), np.int64)
        first[1:] = np.cumsum(n_pieces)[:-1]
        total = int(n_pieces.sum())
        whole_ids, whole = keep[~split], first[~split]
        count = np.zeros(total)
        xyxy = np.zeros((total, 4))
        across = np.zeros(total)
        is_piece = np.repeat(split, n_pieces)
        count[whole] = self.area[whole_ids]
        xyxy[whole] = np.column_stack((self.left[whole_ids], self.top[whole_ids], self.right[whole_ids] + 1,
                                       self.bottom[whole_ids] + 1))
        unit_of_label = np.full(self.n_labels, -1, np.int64)
        unit_of_label[whole_ids] = whole
        run_unit = unit_of_label[r.lab]
        whole_runs = np.flatnonzero(run_unit >= 0)
        # (astype: bincount of nothing is int, even with weights)
        index_sum = np.bincount(run_unit[whole_runs], minlength=total, weights=r.sums(
            integral, r.v[whole_runs], r.a[whole_runs], r.b[whole_runs])).astype(np.float64)
        if split.any():
            seg_unit, seg_lab, seg_v, seg_a, seg_b = self._pieces(keep, split, n_pieces, first, length)
            n = seg_b - seg_a
            count += np.bincount(seg_unit, weights=n, minlength=total)
            index_sum += np.bincount(seg_unit, weights=r.sums(integral, seg_v, seg_a, seg_b), minlength=total)
            big = np.iinfo(np.int64).max
            lo_u, lo_v = np.full(total, big), np.full(total, big)
            hi_u, hi_v = np.full(total, -1), np.full(total, -1)
            np.minimum.at(lo_u, seg_unit, seg_a)
            np.maximum.at(hi_u, seg_unit, seg_b - 1)
            np.minimum.at(lo_v, seg_unit, seg_v)
            np.maximum.at(hi_v, seg_unit, seg_v)
            # across the axis: u·dv − v·du, monotonic along a segment, so its extremes are at the end pixels
            av, au = self.axis_v[seg_lab], self.axis_u[seg_lab]
            c_a, c_b = seg_a * av - seg_v * au, (seg_b - 1) * av - seg_v * au
            lo_c, hi_c = np.full(total, np.inf), np.full(total, -np.inf)
            np.minimum.at(lo_c, seg_unit, np.minimum(c_a, c_b))
            np.maximum.at(hi_c, seg_unit, np.maximum(c_a, c_b))
            p = is_piece
            xyxy[p] = np.column_stack((lo_u[p], lo_v[p], hi_u[p] + 1, hi_v[p] + 1))
            across[p] = hi_c[p] - lo_c[p] + 1.0
        return _Units(count, xyxy, index_sum, is_piece, across)

    def _pieces(self, keep: np.ndarray, split: np.ndarray, n_pieces: np.ndarray, first: np.ndarray,
                length: np.ndarray) -> tuple[np.ndarray, ...]:
        """Row segments of the split components, each inside one piece: ``(unit, label, v, a, b)``.

        Piece ``k`` of ``n`` holds the pixels with ``floor((t − t_min) / L × n) = k`` (``t`` the projection on
        the axis, ``L`` the extent), evaluated per pixel exactly as the per-pixel version does. It is monotonic
        along a run, so a run whose two end pixels fall in the same piece lies in it whole. A run that piece
        boundaries cross is cut where they cross: the crossing column is predicted from the line ``t = t_k`` and
        confirmed by evaluating the piece of the pixels around it (a run where that fails, e.g. an axis within
        1e-6 of vertical, is cut into single pixels instead).
        """
        r = self.runs
        ids = keep[split]
        span = np.zeros(self.n_labels)
        span[ids] = length[split]
        npc = np.zeros(self.n_labels, np.int64)
        npc[ids] = n_pieces[split]
        base = np.zeros(self.n_labels, np.int64)
        base[ids] = first[split]
        in_split = npc[r.lab[self._cand_runs]] > 0
        idx = self._cand_runs[in_split]
        ta, tb = self._t_ends[0][in_split], self._t_ends[1][in_split]
        lab = r.lab[idx]

        def piece(lab: np.ndarray, v: np.ndarray, u: np.ndarray, t: np.ndarray | None = None) -> np.ndarray:
            t = self._along(lab, v, u) if t is None else t
            return np.minimum(((t - self._tmin[lab]) / span[lab] * npc[lab]).astype(np.int64), npc[lab] - 1)

        wa, wb = piece(lab, r.v[idx], r.a[idx], ta), piece(lab, r.v[idx], r.b[idx] - 1, tb)
        whole = wa == wb
        out = [(base[lab[whole]] + wa[whole], lab[whole], r.v[idx[whole]], r.a[idx[whole]], r.b[idx[whole]])]
        crossed = np.flatnonzero(~whole)
        if len(crossed):
            cut, pixels = self._cut(idx[crossed], wa[crossed], wb[crossed], span, npc, piece)
            out.append((base[cut[1]] + cut[0], *cut[1:]))
            if len(pixels):  # fallback: single pixels
                pl, pv, pa, n = r.lab[pixels], r.v[pixels], r.a[pixels], r.b[pixels] - r.a[pixels]
                run = np.repeat(np.arange(len(pixels)), n)
                u = pa[run] + (np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n))
                out.append((base[pl[run]] + piece(pl[run], pv[run], u), pl[run], pv[run], u, u + 1))
        return tuple(np.concatenate(x) for x in zip(*out, strict=True))

    def _cut(self, runs: np.ndarray, wa: np.ndarray, wb: np.ndarray, span: np.ndarray, npc: np.ndarray,
             piece: Callable[..., np.ndarray]) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """Cut runs (ids ``runs``, end pixels in pieces ``wa != wb``) at the piece boundaries that cross them.

        Returns ``((piece, label, v, a, b) of the sub-runs, ids of the runs that could not be cut)``.
        """
        r = self.runs
        lab, v, a, b = r.lab[runs], r.v[runs], r.a[runs], r.b[runs]
        up = wb > wa  # the piece grows along the run
        m = np.abs(wb - wa)  # boundaries crossed
        # boundary j of a run (j = 0 … m − 1, in column order) separates pieces p_j and p_j ± 1
        bnd_run = np.repeat(np.arange(len(runs)), m)
        j = np.arange(int(m.sum())) - np.repeat(np.cumsum(m) - m, m)
        k = np.where(up[bnd_run], wa[bnd_run] + 1 + j, wa[bnd_run] - j)  # first piece past the boundary (up),
        # or the piece the boundary leaves (down): the pixels past it are in pieces < k
        bl, bv, ba, bb = lab[bnd_run], v[bnd_run], a[bnd_run], b[bnd_run]
        t_k = self._tmin[bl] + k * span[bl] / npc[bl]
        au = self.axis_u[bl]
        with np.errstate(divide="ignore", invalid="ignore"):
            u_star = self.centre_u[bl] + (t_k - (bv - self.centre_v[bl]) * self.axis_v[bl]) / au
        guess = np.where(np.isfinite(u_star), np.ceil(u_star), ba).astype(np.int64)
        # "past" = on the far side of the boundary. The boundary column is past, and the column before it is
        # not: check the guess and its left neighbour; where the prediction missed, 9 columns around it
        pos = np.zeros(len(guess), np.int64)
        ok_b = np.zeros(len(guess), bool)
        todo = np.arange(len(guess))
        for offsets in (np.arange(-1, 1), np.arange(-4, 5)):
            g_bl, g_bv, g_k, g_up = bl[todo], bv[todo], k[todo], up[bnd_run[todo]]
            cols = np.clip(guess[todo, None] + offsets, ba[todo, None], bb[todo, None] - 1)
            pw = piece(np.repeat(g_bl, len(offsets)), np.repeat(g_bv, len(offsets)), cols.reshape(-1))
            pw = pw.reshape(len(todo), len(offsets))
            past = np.where(g_up[:, None], pw >= g_k[:, None], pw < g_k[:, None])
            found = past[:, 1:] & ~past[:, :-1] & (cols[:, 1:] == cols[:, :-1] + 1)
            hit = found.any(axis=1)
            pos[todo[hit]] = cols[np.flatnonzero(hit), 1 + np.argmax(found[hit], axis=1)]
            ok_b[todo[hit]] = True
            todo = todo[~hit]
            if len(todo) == 0:
                break
        ok_run = np.ones(len(runs), bool)
        np.logical_and.at(ok_run, bnd_run, ok_b)
        # sub-runs of the runs cut cleanly: m + 1 each, between a, the boundary columns and b
        good = np.flatnonzero(ok_run)
        mg = m[good]
        first_b = (np.cumsum(m) - m)[good]
        sub_run = np.repeat(np.arange(len(good)), mg + 1)
        jj = np.arange(int((mg + 1).sum())) - np.repeat(np.cumsum(mg + 1) - (mg + 1), mg + 1)
        g = good[sub_run]
        last = jj == mg[sub_run]
        start = np.where(jj == 0, a[g], pos[np.maximum(first_b[sub_run] + jj - 1, 0)])
        end = np.where(last, b[g], pos[np.minimum(first_b[sub_run] + jj, len(pos) - 1)])
        sub_piece = np.where(up[g], wa[g] + jj, wa[g] - jj)
        keep = end > start
        sub = (sub_piece[keep], lab[g][keep], v[g][keep], start[keep], end[keep])
        return sub, runs[~ok_run]


def _sum_squares_to(m: np.ndarray) -> np.ndarray:
    """``0² + 1² + … + m²`` (0 for ``m < 1``), exact int64."""
    return m * (m + 1) * (2 * m + 1) // 6


def _segment(image_bgr: np.ndarray, index: VegetationIndex, threshold: ThresholdMethod | float,
             min_index: float | None, adaptive_window_frac: float, open_px: int | None, close_px: int | None,
             min_brightness: float = 30.0) -> tuple[np.ndarray, float, np.ndarray]:
    """Shared body of :func:`vegetation_mask` and the detector: ``(mask (H, W) uint8 0/1, threshold, index (H, W))``.

    The mask stays uint8 (what OpenCV's morphology and labelling take) and is 0/1, so that ``mask.view(bool)`` is
    the bool mask without another pass.
    """
    if index in ("exg", "exgr"):  # into a scratch array: the index does not leave the detector
        image = _check_image(image_bgr)
        values = _exg_into(image, index, min_brightness, work_buffer("index", image.shape[:2], np.float32))
    else:
        values = vegetation_index(image_bgr, index, min_brightness=min_brightness)
    floor = DEFAULT_MIN_INDEX[index] if min_index is None else float(min_index)
    if threshold == "otsu":
        fast = _otsu_float32(values)  # the index is finite: no range check
        thr = max(_otsu_reference(values, OTSU_BINS) if fast is None else fast, floor)
        mask_u8 = _above(values, thr)
    elif threshold == "adaptive":
        window = _odd(adaptive_window_frac * min(values.shape), minimum=3)
        local = cv2.blur(values, (window, window), borderType=cv2.BORDER_REFLECT)
        thr = floor
        mask_u8 = ((values > local) & (values > floor)).astype(np.uint8)
    elif isinstance(threshold, (int, float)) and not isinstance(threshold, bool):
        # A fixed threshold is the user's number; the floor applies only if they also set one.
        thr = float(threshold) if min_index is None else max(float(threshold), floor)
        mask_u8 = _above(values, thr)
    else:
        raise InputError(f"unknown threshold {threshold!r}; expected one of {', '.join(THRESHOLDS)} or a number",
                         field="threshold")
    auto_open, auto_close = default_morphology_px(values.shape)
    for size, op in ((auto_open if open_px is None else open_px, cv2.MORPH_OPEN),
                     (auto_close if close_px is None else close_px, cv2.MORPH_CLOSE)):
        if size and size > 1:
            kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (int(size), int(size)))
            mask_u8 = cv2.morphologyEx(mask_u8, op, kernel)
    if mask_u8.size == 1:  # OpenCV takes a 1 × 1 array for a scalar (see _above)
        return (mask_u8 & 1).astype(np.uint8), thr, values
    return cv2.bitwise_and(mask_u8, 1), thr, values


def _above(values: np.ndarray, threshold: float) -> np.ndarray:
    """``values > threshold`` as a 0/255 uint8 mask, compared in float32 like NumPy. OpenCV's compare refuses a
    1 × 1 array against a number (it takes the array for a scalar), so that one goes through NumPy."""
    if values.size == 1:
        return np.where(values > np.float32(threshold), np.uint8(255), np.uint8(0))
    return cv2.compare(values, threshold, cv2.CMP_GT)


def _check_image(image_bgr: np.ndarray) -> np.ndarray:
    image = np.asarray(image_bgr)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or image.shape[0] == 0 or image.shape[1] == 0:
        raise InputError(f"expected a (H, W, 3) uint8 BGR image, got shape {image.shape} dtype {image.dtype}",
                         field="image_bgr")
    return image


def _sizes_with_perspective(sizes: np.ndarray, v: np.ndarray, weight: np.ndarray, v_all: np.ndarray,
                            median: float) -> np.ndarray:
    """The plant size expected at each component's centroid row ``v_all`` (px), from the compact components'
    ``sizes`` at their rows ``v``: the line through the (weighted median row, weighted median size) of the upper
    and of the lower half of them.

    A plant's image size is proportional to ``v − v_horizon`` on a flat field (pinhole camera, little roll), so
    the near plants of a steep camera are several times the far ones, and one size cuts the near row strips too
    finely and the far ones too coarsely. Medians, each capped as the overall one is (no component outweighs the
    others of its half), so that one cluster of merged near plants cannot tilt the line. The line is used only
    when it grows downwards and each half has :data:`PLANT_SIZE_MIN_COMPONENTS` components, and it is held within
    :data:`PLANT_SIZE_RANGE` of the overall ``median``; otherwise every component gets the median.
    """
    out = np.full(len(v_all), median)
    if len(sizes) < 2 * PLANT_SIZE_MIN_COMPONENTS:
        return out
    order = np.argsort(v, kind="stable")
    half = len(order) // 2
    points = []
    for part in (order[:half], order[half:]):
        w = _capped(weight[part])
        points.append((_weighted_median(v[part], w), _weighted_median(sizes[part], w)))
    (v_up, s_up), (v_low, s_low) = points
    if not (v_low > v_up and s_low > s_up):
        return out
    slope = (s_low - s_up) / (v_low - v_up)
    lo, hi = PLANT_SIZE_RANGE
    return np.clip(s_up + slope * (v_all - v_up), lo * median, hi * median)


def _capped(weight: np.ndarray) -> np.ndarray:
    """The weights with the largest lowered to the sum of the others (a median of several, not of one)."""
    if len(weight) < 2:
        return weight
    top = int(np.argmax(weight))
    out = weight.copy()
    out[top] = min(out[top], out.sum() - out[top])
    return out


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, cumulative[-1] / 2)])


def _odd(value: float, minimum: int = 1) -> int:
    n = max(minimum, int(round(value)))
    return n if n % 2 else n + 1

"""Mount from a structure-from-motion reconstruction of a short stretch of the drive (pycolmap, the ``[colmap]``
extra): an estimate independent of the row method, and the focal length when no intrinsics are known.

Pipeline (pycolmap 4.2 CPU):

1. every ``every``-th frame of the stretch is written to a temporary folder;
2. ``pycolmap.extract_features`` (SIFT, one shared camera, ``CameraMode.SINGLE``) and ``match_sequential``;
3. ``pycolmap.incremental_mapping``; the largest model is kept. With intrinsics the camera is fixed (``OPENCV``
   or ``FULL_OPENCV``, principal point + 0.5 px: COLMAP, like this project, puts the origin at the pixel
   corner); without them a ``SIMPLE_RADIAL`` camera starts at ``focal_guess_px`` (1.2 × the width) and the
   bundle adjustment refines focal length and ``k``;
4. the **ground plane** by RANSAC on the reconstructed points (soil texture dominates the SIFT points, so this is
   the soil itself, not the leaves), refined by least squares on its inliers, its normal turned toward the
   cameras;
5. the tractor frame: ``Z`` the plane normal, ``Y`` the direction of travel (the camera path's tangent,
   projected onto the plane), so **yaw is relative to the direction of travel** (no side-slip assumed), which is
   the tractor's axis even when it weaves; pitch and roll per image from
   :func:`cropline.calib.mount.mount_from_pose`, then their median;
6. **metric scale**: from ``speed_kmh`` (distance between frames) when given, else from the row spacing — the
   green (vegetation-coloured) points projected on the plane, across the travel direction, scored by a comb of
   period ``P`` (teeth minus gaps, which rejects the harmonics ``P/2``, ``2P``); ``scale = S / P``;
7. camera height = mean distance of the camera centres from the plane × scale.

Uncertainty: a bootstrap over the reconstructed points (plane and scale refitted) combined with the scatter of
the per-image attitudes. The reconstruction itself (a wrong focal length, drift along a long stretch) is not in
it: compare with the row method (:func:`cropline.calib.selfcal.combine_estimates` reports the disagreement).
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np

from cropline.calib.mount import mount_from_pose
from cropline.calib.selfcal import MountEstimate, read_video_frames
from cropline.errors import InputError
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount

#: COLMAP's principal point − OpenCV's (COLMAP counts from the pixel corner, OpenCV from its centre).
COLMAP_PIXEL_OFFSET = 0.5


def _require_pycolmap():
    try:
        import pycolmap
    except ImportError:
        raise ImportError("pycolmap is not installed: pip install 'cropline[colmap]' (pycolmap 4.2, CPU)") from None
    return pycolmap


def _camera_spec(intr: CameraIntrinsics | None, width: int, height: int, focal_guess_px: float | None
                 ) -> tuple[str, str, bool]:
    """``(model name, params string, refine)`` for COLMAP's image reader."""
    if intr is None:
        f = focal_guess_px or 1.2 * width
        return "SIMPLE_RADIAL", f"{f},{width / 2},{height / 2},0", True
    d = np.zeros(8)
    d[: min(intr.dist_coeffs.size, 8)] = intr.dist_coeffs[:8]
    cx, cy = intr.cx + COLMAP_PIXEL_OFFSET, intr.cy + COLMAP_PIXEL_OFFSET
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    if abs(k3) > 0 or np.any(d[5:] != 0):
        return "FULL_OPENCV", ",".join(map(str, (intr.fx, intr.fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6))), False
    return "OPENCV", ",".join(map(str, (intr.fx, intr.fy, cx, cy, k1, k2, p1, p2))), False


def reconstruct(images_dir: Path, work: Path, intr: CameraIntrinsics | None, size: tuple[int, int],
                focal_guess_px: float | None = None, num_threads: int = 2, mask_dir: Path | None = None,
                init_min_tri_angle_deg: float = 4.0):
    """Features, sequential matching and incremental mapping; the largest model (``pycolmap.Reconstruction``)."""
    pycolmap = _require_pycolmap()
    # warnings and errors only (its INFO lines would bury the progress bar); CROPLINE_COLMAP_LOGLEVEL=0 for all
    pycolmap.logging.minloglevel = int(os.environ.get("CROPLINE_COLMAP_LOGLEVEL", "2"))
    db = work / "database.db"
    if db.exists():
        db.unlink()
    model, params, refine = _camera_spec(intr, size[0], size[1], focal_guess_px)
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = model
    reader.camera_params = params
    if mask_dir is not None:
        reader.mask_path = str(mask_dir)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.sift.max_num_features = 4000
    extraction.use_gpu = False
    pycolmap.extract_features(db, images_dir, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = num_threads
    matching.use_gpu = False
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = 8
    pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = num_threads
    opts.ba_refine_focal_length = refine
    opts.ba_refine_extra_params = refine
    opts.ba_refine_principal_point = False
    opts.multiple_models = False
    opts.random_seed = 0
    # a drive is forward motion over a plane: COLMAP's default initial pair (≥ 16° triangulation angle, not mostly
    # forward motion) is rarely found there
    opts.mapper.init_min_tri_angle = init_min_tri_angle_deg
    opts.mapper.init_max_forward_motion = 0.999
    out = work / "sparse"
    out.mkdir(exist_ok=True)
    models = pycolmap.incremental_mapping(db, images_dir, out, options=opts)
    if not models:
        raise RuntimeError("pycolmap reconstructed no model (too little texture or motion in the frames)")
    return max(models.values(), key=lambda r: r.num_reg_images())


def _fit_plane(points: np.ndarray, threshold: float, rng: np.random.Generator, iterations: int = 300
               ) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC plane ``n·x = d`` (unit ``n``), refined on its inliers by SVD; returns ``(n, d, inliers)``."""
    best = None
    n_pts = len(points)
    for _ in range(iterations):
        sample = points[rng.choice(n_pts, 3, replace=False)]
        n = np.cross(sample[1] - sample[0], sample[2] - sample[0])
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n /= norm
        inl = np.abs(points @ n - n @ sample[0]) < threshold
        if best is None or inl.sum() > best.sum():
            best = inl
    if best is None or best.sum() < 10:
        raise RuntimeError("no ground plane found among the reconstructed points")
    for _ in range(3):
        p = points[best]
        c = p.mean(axis=0)
        n = np.linalg.svd(p - c, full_matrices=False)[2][-1]
        d = float(n @ c)
        best = np.abs(points @ n - d) < threshold
    return n, d, best


def _comb_period(x: np.ndarray, p_lo: float, p_hi: float, n: int = 600) -> tuple[float, float]:
    """The row period of points' across-track coordinates ``x`` by comb contrast; ``(period, score)``.

    Score: (points within ±P/8 of a tooth − points within ±P/8 of a gap) / √(teeth across the points' span), i.e.
    the per-tooth contrast × √teeth. Half the true period puts every other tooth in a gap (its per-tooth density
    halves: 0.71 of the score), twice the period puts rows in the gaps (≈ 0).
    """
    periods = np.exp(np.linspace(np.log(p_lo), np.log(p_hi), n))
    span = max(float(np.percentile(x, 98) - np.percentile(x, 2)), 1e-12)
    best = (math.nan, -np.inf)
    for p in periods:
        z = np.exp(2j * np.pi * x / p)
        phase = np.angle(z.mean())
        t = np.mod(x / p - phase / (2 * np.pi) + 0.5, 1.0) - 0.5  # 0 on the teeth
        on = np.count_nonzero(np.abs(t) < 0.125)
        off = np.count_nonzero(np.abs(np.abs(t) - 0.5) < 0.125)
        score = (on - off) / math.sqrt(max(span / p, 1.0))
        if score > best[1]:
            best = (float(p), float(score))
    return _refine_period(x, *best)


def _refine_period(x: np.ndarray, period: float, score: float) -> tuple[float, float]:
    """Least squares ``x = c + k·P`` on the points within ±P/4 of their row (rows numbered from the comb)."""
    if not math.isfinite(period):
        return period, score
    for _ in range(3):
        c = period * np.angle(np.exp(2j * np.pi * x / period).mean()) / (2 * np.pi)
        k = np.round((x - c) / period)
        near = np.abs(x - c - k * period) < period / 4
        if np.unique(k[near]).size < 2:
            break
        a = np.column_stack((np.ones(near.sum()), k[near]))
        sol, *_ = np.linalg.lstsq(a, x[near], rcond=None)
        period = float(sol[1])
    return period, score


def _green(colors: np.ndarray) -> np.ndarray:
    c = colors.astype(np.float64) + 1e-6
    s = c.sum(axis=1, keepdims=True)
    r, g, b = (c / s).T
    return (2 * g - r - b) > 0.1


def mount_from_reconstruction(rec, row_spacing_mm: float | None, *, speed_mm_per_frame: float | None = None,
                              rng_seed: int = 0, bootstrap: int = 40, max_attitude_spread_deg: float = 3.0,
                              systematic_angle_deg: float = 0.25, systematic_height_frac: float = 0.005,
                              plane_tol_frac: float = 0.005) -> dict:
    """Mount values (and their spread) from a reconstruction; see the module docstring.

    ``systematic_*``: added in quadrature to the bootstrap: over 12 random mounts in
    ``benchmarks/selfcal_accuracy.py`` the reconstructed attitude was biased (pitch +0.03 … +0.58°, median
    0.11°, roll similar) where the bootstrap said 0.05°: forward motion over a plane leaves the rotation and
    the translation direction weakly separated. The plane is fitted to the soil points only (non-green).
    """
    rng = np.random.default_rng(rng_seed)
    images = sorted((rec.image(i) for i in rec.reg_image_ids()), key=lambda im: im.name)
    if len(images) < 3:
        raise RuntimeError(f"only {len(images)} images registered")
    pts = [(p.xyz, p.color, p.track.length()) for p in rec.points3D.values()]
    xyz = np.array([p[0] for p in pts])
    colors = np.array([p[1] for p in pts])
    tracks = np.array([p[2] for p in pts])
    keep = tracks >= 3
    xyz, colors = xyz[keep], colors[keep]
    if len(xyz) < 50:
        raise RuntimeError(f"only {len(xyz)} well-tracked points reconstructed")
    centres = np.array([im.projection_center() for im in images])
    # scale of the scene: the median camera-to-point distance; plane tolerance 1 % of it
    scene = float(np.median(np.linalg.norm(xyz - centres.mean(axis=0), axis=1)))
    # the plane from the soil only: leaves stand up to a plant's height above it and tilt the fit (measured: pitch
    # +0.1 … +0.6° with them)
    soil = ~_green(colors)
    ground_pts = xyz[soil] if soil.sum() >= 50 else xyz
    n, d, inl_soil = _fit_plane(ground_pts, plane_tol_frac * scene, rng)
    inl = np.abs(xyz @ n - d) < plane_tol_frac * scene
    heights = centres @ n - d
    if np.median(heights) < 0:
        n, d, heights = -n, -d, -heights
    h_rec = float(np.mean(heights))

    def frames_from(normal: np.ndarray) -> list[np.ndarray]:
        """World → tractor rotation per image: Z the normal, Y the local direction of travel on the plane."""
        out = []
        for i in range(len(images)):
            a, b = max(i - 1, 0), min(i + 1, len(images) - 1)
            t = centres[b] - centres[a]
            t = t - (t @ normal) * normal
            t /= max(np.linalg.norm(t), 1e-12)
            x = np.cross(t, normal)
            out.append(np.vstack([x, t, normal]))
        return out

    def attitudes(normal: np.ndarray) -> np.ndarray:
        vals = []
        for im, r_tw in zip(images, frames_from(normal), strict=True):
            cam_from_world = im.cam_from_world() if callable(im.cam_from_world) else im.cam_from_world
            r_cw = np.asarray(cam_from_world.rotation.matrix())
            pose = np.eye(4)
            pose[:3, :3] = r_tw @ r_cw.T
            m = mount_from_pose(_safe_pose(pose))
            vals.append((m.pitch_deg, m.roll_deg, m.yaw_deg))
        return np.asarray(vals)

    att = attitudes(n)
    unwrapped = np.degrees(np.unwrap(np.radians(att[:, :2]), axis=0))  # roll near ±180° must not read as 360°
    spread = float(np.max(np.ptp(unwrapped, axis=0)))
    if spread > max_attitude_spread_deg:
        raise RuntimeError(f"the reconstruction is bent: the camera's pitch/roll on the ground plane spans "
                           f"{spread:.1f}° over the stretch (a rigid mount: ~0); a planar scene with forward motion "
                           "is a known weak case for structure from motion")
    # travel per frame in reconstruction units
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    # across-track coordinate of the green points on the plane (mean travel direction)
    travel = centres[-1] - centres[0]
    travel = travel - (travel @ n) * n
    travel /= np.linalg.norm(travel)
    across = np.cross(travel, n)
    on_plane = inl | (np.abs(xyz @ n - d) < 0.05 * scene)
    green = _green(colors) & on_plane
    period = score = math.nan
    if row_spacing_mm is not None and green.sum() >= 30:
        xg = xyz[green] @ across
        # heights 0.4 … 8 m
        p_lo, p_hi = row_spacing_mm * h_rec / 8000.0, row_spacing_mm * h_rec / 400.0
        period, score = _comb_period(xg, p_lo, p_hi)
    if speed_mm_per_frame is not None:
        scale = speed_mm_per_frame / float(np.median(steps))
        scale_source = "speed"
    elif math.isfinite(period):
        scale = row_spacing_mm / period
        scale_source = "row spacing"
    else:
        raise RuntimeError("no metric scale: give --speed-kmh, or the rows are not visible among the green points")

    boot = []
    for _ in range(bootstrap):
        idx = rng.choice(len(xyz), len(xyz))
        sub = xyz[idx]
        soil_b = soil[idx] if soil.sum() >= 50 else np.ones(len(idx), bool)
        try:
            nb, db, inb = _fit_plane(sub[soil_b], plane_tol_frac * scene, rng, iterations=60)
        except RuntimeError:
            continue
        hb = centres @ nb - db
        if np.median(hb) < 0:
            nb, db, hb = -nb, -db, -hb
        sb = scale
        if scale_source == "row spacing":
            gb = green[idx]
            if gb.sum() >= 30:
                pb, _ = _comb_period(sub[gb] @ across, 0.8 * period, 1.25 * period)
                sb = row_spacing_mm / pb
        ab = np.median(attitudes(nb), axis=0)
        boot.append((float(np.mean(hb)) * sb, *ab))
    boot = np.asarray(boot)
    med = np.median(att, axis=0)
    scatter = 1.2533 * np.std(att, axis=0, ddof=1) / math.sqrt(len(att))  # of a median
    std_boot = np.std(boot, axis=0, ddof=1) if len(boot) > 2 else np.full(4, np.inf)
    return {
        "height_mm": h_rec * scale, "pitch_deg": float(med[0]), "roll_deg": float(med[1]), "yaw_deg": float(med[2]),
        "std": {"height_mm": float(math.hypot(std_boot[0], systematic_height_frac * h_rec * scale)),
                "pitch_deg": float(math.hypot(std_boot[1], scatter[0], systematic_angle_deg)),
                "roll_deg": float(math.hypot(std_boot[2], scatter[1], systematic_angle_deg)),
                "yaw_deg": float(math.hypot(std_boot[3], scatter[2]))},
        "scale_mm_per_unit": scale, "scale_source": scale_source, "period_score": score,
        "images": len(images), "points": int(len(xyz)), "plane_inliers": int(inl.sum()),
        "green_points": int(green.sum()), "per_image_deg": att.tolist(),
    }


def _safe_pose(pose: np.ndarray) -> np.ndarray:
    pose = pose.copy()
    pose[2, 3] = 1.0  # height is set separately; mount_from_pose reads only the rotation here
    return pose


def estimate_mount_colmap(video: str | Path, row_spacing_mm: float | None, *, intrinsics: CameraIntrinsics | None = None,
                          speed_kmh: float | None = None, focal_guess_px: float | None = None, every: int = 2,
                          start: int = 0, max_frames: int = 24, work_dir: str | Path | None = None,
                          progress: bool = False, lateral_mm: float = 0.0, forward_mm: float = 0.0,
                          fps: float | None = None, mask_top_frac: float = 0.35) -> MountEstimate:
    """The mount (and, without ``intrinsics``, the focal length) from a pycolmap reconstruction of a stretch.

    ``mask_top_frac``: features only below this fraction of the image height (the far field, where a pixel
    covers decimetres and the crop blurs into a tint, gives no usable matches).
    """
    pycolmap = _require_pycolmap()
    tmp_owner = None
    if work_dir is None:
        tmp_owner = tempfile.mkdtemp(prefix="cropline_colmap_")
        work = Path(tmp_owner)
    else:
        work = Path(work_dir)
        shutil.rmtree(work, ignore_errors=True)
        work.mkdir(parents=True)
    try:
        images = work / "images"
        images.mkdir()
        masks = work / "masks"
        masks.mkdir()
        size = None
        mask = None
        from tqdm import tqdm

        for index, image in tqdm(read_video_frames(video, every=every, start=start, max_frames=max_frames),
                                 total=max_frames, desc="pycolmap frames", unit="frame", disable=not progress):
            cv2.imwrite(str(images / f"f{index:06d}.png"), image)
            size = (image.shape[1], image.shape[0])
            if mask is None:
                mask = np.zeros(image.shape[:2], np.uint8)
                mask[int(round(mask_top_frac * image.shape[0])):] = 255
            cv2.imwrite(str(masks / f"f{index:06d}.png.png"), mask)
        if size is None:
            raise InputError("no frame could be read", path=video)
        rec = reconstruct(images, work, intrinsics, size, focal_guess_px, mask_dir=masks)
        speed_per_frame = None
        if speed_kmh is not None:
            if fps is None:
                cap = cv2.VideoCapture(str(video))
                fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
                cap.release()
            speed_per_frame = speed_kmh / 3.6 * 1000.0 / fps * every
        vals = mount_from_reconstruction(rec, row_spacing_mm, speed_mm_per_frame=speed_per_frame)
        cam = rec.cameras[next(iter(rec.cameras))]
        params = np.asarray(cam.params)
        extra = {k: v for k, v in vals.items() if k not in ("height_mm", "pitch_deg", "roll_deg", "yaw_deg", "std")}
        extra["reprojection_px"] = float(rec.compute_mean_reprojection_error())
        if intrinsics is None:
            f, cx, cy, k = params[:4]
            extra["focal_px"] = float(f)
            extra["intrinsics"] = CameraIntrinsics.from_pinhole(f, f, cx - COLMAP_PIXEL_OFFSET, cy - COLMAP_PIXEL_OFFSET,
                                                                size[0], size[1], (k, 0.0, 0.0, 0.0, 0.0))
        mount = CameraMount(vals["height_mm"], vals["pitch_deg"], vals["roll_deg"], vals["yaw_deg"], lateral_mm,
                            forward_mm)
        notes = ("pycolmap: yaw relative to the direction of travel (no side-slip), ground plane by RANSAC on the "
                 f"reconstructed points, metric scale from the {vals['scale_source']}",)
        return MountEstimate(mount, vals["std"], "colmap", tuple(range(vals["images"])), (), {},
                             extra["reprojection_px"], 0.0, None, np.zeros(0), notes, extra)
    finally:
        if tmp_owner is not None:
            shutil.rmtree(tmp_owner, ignore_errors=True)
        del pycolmap

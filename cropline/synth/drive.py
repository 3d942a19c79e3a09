"""A synthetic drive along the rows: a trajectory rendered frame by frame into ``drive.mp4`` with ground truth.

Output folder (written atomically; an existing one is replaced only with ``force``):

* ``drive.mp4`` — the camera's frames (``mp4v``; OpenCV's H.264 writer is not available everywhere);
* ``ground_truth.csv`` — one row per frame: ``frame, time_s, distance_mm, lateral_mm, heading_deg, offset_mm,
  camera_offset_mm, n_plants_visible``. ``distance_mm`` is the tractor origin's ``y_field`` (distance along the
  rows), ``lateral_mm``/``heading_deg`` its pose in the field. ``offset_mm`` is the lateral offset of the
  implement's reference point (the camera file's ``implement_*``, default the tractor origin) and
  ``camera_offset_mm`` that of the camera's foot point (``mount_lateral_mm``, ``mount_forward_mm``), both from
  :func:`cropline.geometry.frames.offset_from_field_pose` — the pipeline's own definition, so the two agree by
  construction. ``n_plants_visible``: maize plants whose ground point is inside the image; ``curvature_1pm``: the
  centre row's curvature where the implement's lateral axis crosses it (1/m, positive bending right; 0 for
  straight rows). With curved rows (``FieldSpec.row_shape``, :mod:`cropline.synth.curves`) ``lateral_mm`` and
  ``heading_deg`` are relative to the row (``heading_deg`` from the row's tangent at that crossing) and the offsets
  are exact along the curve (:func:`cropline.synth.curves.offsets_along_curve`);
* ``plants.csv`` — every plant of the field: ``id, x_field_mm, y_field_mm, kind (maize|weed), stage, height_mm,
  missing`` (``stage`` is the V-stage for maize, the weed type for weeds: broadleaf or grass);
* ``boxes.csv`` — per frame, the box of every drawn plant at least :data:`BOX_MIN_PX` wide and tall in the image:
  ``frame, plant_id, kind, u1_px, v1_px, u2_px, v2_px, u_contact_px, v_contact_px, x_tractor_mm, y_tractor_mm``
  (detector ground truth; boxes clipped to the image, contact = the ground point's pixel);
* ``yaw.csv`` — ``time_s, heading_deg``: the tractor's heading in the world (clockwise positive), exact, as an
  INS would log it (``cropline offset --yaw-log``: the ground map);
* ``camera.yaml`` — the camera file used; ``drive.json`` — every parameter, the seed and the row count.

Time and distance: the tractor covers path length at ``speed_kmh``; frame ``k`` is at ``time_s = k / fps``. With
``heading="follow"`` the path length is ``ds = dy / cos(heading)``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cropline import __version__
from cropline.errors import InputError, StorageError
from cropline.fileio import atomic_dir, decoded_frame_count, free_bytes, open_video_writer
from cropline.geometry.camera import CameraModel
from cropline.geometry.camfile import CameraFile, load_camera_file, save_camera_file
from cropline.geometry.frames import offset_from_field_pose
from cropline.geometry.intrinsics import CameraIntrinsics
from cropline.geometry.mount import CameraMount
from cropline.synth.curves import RowShape, offsets_along_curve, world_poses
from cropline.synth.field import FieldScene, FieldSpec, scene_for_drive
from cropline.synth.plants import KIND_NAMES
from cropline.synth.trajectory import PoseTrack, TrajectorySpec, trajectory

GROUND_TRUTH_COLUMNS = ("frame", "time_s", "distance_mm", "lateral_mm", "heading_deg", "offset_mm",
                        "camera_offset_mm", "n_plants_visible", "curvature_1pm")
#: The columns written before curved rows (read back as straight, ``curvature_1pm`` 0).
_GROUND_TRUTH_COLUMNS_V1 = GROUND_TRUTH_COLUMNS[:-1]
PLANT_COLUMNS = ("id", "x_field_mm", "y_field_mm", "kind", "stage", "height_mm", "missing")
BOX_COLUMNS = ("frame", "plant_id", "kind", "u1_px", "v1_px", "u2_px", "v2_px", "u_contact_px", "v_contact_px",
               "x_tractor_mm", "y_tractor_mm")
VIDEO_FOURCC = "mp4v"
# Plants smaller than this in the image (either side, px) are left out of boxes.csv: no detector sees them, and the
# distant rows hold hundreds of them per frame.
BOX_MIN_PX = 2.0
# Path-length grid for turning distance along the path into time (mm): fine against any trajectory's curvature.
_PATH_STEP_MM = 5.0


def paper_d435_camera() -> CameraFile:
    """The paper's camera: D435 colour intrinsics (640×480, fx 421.5221, fy 411.4589, cx 332.4565, cy 249.8554),
    2.5 m above the ground on the cab's centre line, pitched 30° down (SPEC.md, section A)."""
    intr = CameraIntrinsics.from_pinhole(421.5221, 411.4589, 332.4565, 249.8554, 640, 480)
    return CameraFile(intr, CameraMount(height_mm=2500.0, pitch_deg=30.0), camera_name="d435_color_left_paper")


@dataclass(frozen=True)
class DriveSpec:
    """A drive: speed, frame rate, length, trajectory, the field, and the camera's exposure and noise.

    Attributes:
        speed_kmh: forward speed along the path (the paper's field tests: 0.63, 1.56, 2.25 km/h).
        fps: frame rate.
        duration_s: length in time; ignored when ``distance_m`` is given.
        distance_m: length along the rows, instead of ``duration_s``.
        start_mm: ``y_field`` of the tractor origin at frame 0.
        trajectory: lateral offset / heading over the distance (:mod:`cropline.synth.trajectory`).
        field: the field (its own ``seed`` fixes plants and ground).
        exposure_ms: exposure time for motion blur (0: sharp frames).
        noise_dn: sensor noise sigma at mid grey, 8-bit counts.
        seed: the random walk and the sensor noise.
    """

    speed_kmh: float = 1.56
    fps: float = 30.0
    duration_s: float | None = 10.0
    distance_m: float | None = None
    start_mm: float = 0.0
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)
    field: FieldSpec = field(default_factory=FieldSpec)
    exposure_ms: float = 0.0
    noise_dn: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.speed_kmh <= 0 or self.fps <= 0:
            raise ValueError(f"speed_kmh and fps must be positive, got {self.speed_kmh}, {self.fps}")
        if self.distance_m is None and (self.duration_s is None or self.duration_s <= 0):
            raise ValueError(f"duration_s must be positive (or give distance_m), got {self.duration_s}")
        if self.distance_m is not None and self.distance_m <= 0:
            raise ValueError(f"distance_m must be positive, got {self.distance_m}")
        if int(self.seed) < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        if self.exposure_ms < 0 or self.noise_dn < 0:
            raise ValueError(f"exposure_ms and noise_dn must be >= 0, got {self.exposure_ms}, {self.noise_dn}")

    @property
    def speed_mm_s(self) -> float:
        return self.speed_kmh / 3.6 * 1000.0


@dataclass(frozen=True)
class DrivePoses:
    """The pose of every frame, all shape ``(n,)``: ``frame`` int64, ``time_s``, and the :class:`PoseTrack`."""

    frame: np.ndarray
    time_s: np.ndarray
    track: PoseTrack

    def __len__(self) -> int:
        return len(self.frame)


def drive_poses(spec: DriveSpec) -> DrivePoses:
    """Frame times and the tractor pose at each: distance along the path at ``speed_kmh``, pose from the trajectory.

    Path length over a step ``dy`` along the rows is ``hypot(dy, d lateral)``; integrated on a fine grid and
    inverted by interpolation.
    """
    v = spec.speed_mm_s
    if spec.distance_m is not None:
        est_len = spec.distance_m * 1000.0
    else:
        est_len = v * spec.duration_s
    y_end = spec.start_mm + est_len
    shape = spec.field.row_shape
    while True:
        grid = np.arange(spec.start_mm, y_end + _PATH_STEP_MM, _PATH_STEP_MM)
        lat = trajectory(spec.trajectory, grid, seed=spec.seed).lateral_mm + shape.c(grid)
        s = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(grid), np.diff(lat)))))
        duration = s[-1] / v if spec.distance_m is not None else spec.duration_s
        if s[-1] >= v * duration - 1e-6:
            break
        y_end += (v * duration - s[-1]) * 1.5 + _PATH_STEP_MM
    n = int(math.floor(duration * spec.fps + 1e-9))
    if spec.distance_m is not None:
        n += 1  # a frame at both ends of the distance
    n = max(n, 1)
    t = np.arange(n) / spec.fps
    y = np.interp(np.minimum(t * v, s[-1]), s, grid)
    return DrivePoses(np.arange(n, dtype=np.int64), t, trajectory(spec.trajectory, y, seed=spec.seed))


@dataclass(frozen=True)
class GroundTruth:
    """Per-frame ground truth, all shape ``(n,)``: offsets (mm) from the geometry, visible maize plant counts;
    ``heading_deg`` relative to the row at the implement and ``curvature_1pm`` there (curved rows)."""

    offset_mm: np.ndarray
    camera_offset_mm: np.ndarray
    n_plants_visible: np.ndarray
    heading_deg: np.ndarray | None = None
    curvature_1pm: np.ndarray | None = None


def ground_truth_offsets(poses: DrivePoses, camera: CameraFile) -> tuple[np.ndarray, np.ndarray]:
    """``offset_mm`` (implement point) and ``camera_offset_mm`` (camera foot point) per frame, mm (straight rows)."""
    mount = camera.mount
    cam_xy = (mount.lateral_mm, mount.forward_mm) if mount is not None else (0.0, 0.0)
    impl = tuple(float(v) for v in camera.implement_xy_tractor_mm)
    tr = poses.track
    off = np.array([offset_from_field_pose(a, h, impl) for a, h in zip(tr.lateral_mm, tr.heading_deg, strict=True)])
    cam = np.array([offset_from_field_pose(a, h, cam_xy) for a, h in zip(tr.lateral_mm, tr.heading_deg, strict=True)])
    return off, cam


def curved_ground_truth(poses: DrivePoses, camera: CameraFile, shape: RowShape
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World poses and exact truth for rows of any shape, per frame: ``(lateral_world_mm, heading_world_deg,
    offset_mm, camera_offset_mm, heading_deg, curvature_1pm)``; straight rows give :func:`ground_truth_offsets`."""
    tr = poses.track
    if shape.is_straight:
        off, cam = ground_truth_offsets(poses, camera)
        return tr.lateral_mm, tr.heading_deg, off, cam, tr.heading_deg, np.zeros(len(poses))
    mount = camera.mount
    cam_xy = (mount.lateral_mm, mount.forward_mm) if mount is not None else (0.0, 0.0)
    impl = tuple(float(v) for v in camera.implement_xy_tractor_mm)
    lat_w, head_w = world_poses(shape, tr.distance_mm, tr.lateral_mm, tr.heading_deg)
    off, head, kappa = offsets_along_curve(shape, lat_w, tr.distance_mm, head_w, impl)
    cam, _, _ = offsets_along_curve(shape, lat_w, tr.distance_mm, head_w, cam_xy)
    return lat_w, head_w, off, cam, head, kappa


@dataclass(frozen=True)
class DriveResult:
    """What :func:`render_drive` wrote: the folder, the poses and the ground truth, and the field's row count."""

    out_dir: Path
    poses: DrivePoses
    ground_truth: GroundTruth
    n_rows: int

    @property
    def video_path(self) -> Path:
        return self.out_dir / "drive.mp4"

    @property
    def ground_truth_path(self) -> Path:
        return self.out_dir / "ground_truth.csv"


def _camera_file(camera: CameraFile | str | Path | None) -> CameraFile:
    if camera is None:
        return paper_d435_camera()
    if isinstance(camera, CameraFile):
        return camera
    return load_camera_file(camera)


def _write_plants(path: Path, scene: FieldScene) -> None:
    lay, meshes = scene.layout, scene.meshes
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(PLANT_COLUMNS)
        for i in range(len(lay)):
            stage = lay.stage[i] if lay.kind[i] == 0 else lay.species[i]
            w.writerow((i, f"{lay.xy_field_mm[i, 0]:.2f}", f"{lay.xy_field_mm[i, 1]:.2f}", KIND_NAMES[lay.kind[i]],
                        stage, f"{meshes.height_mm[i]:.1f}", int(lay.missing[i])))


def render_drive(spec: DriveSpec, camera: CameraFile | str | Path | None, out_dir: str | Path, *,
                 force: bool = False, progress: bool = True, write_boxes: bool = True) -> DriveResult:
    """Render a drive into ``out_dir`` (see the module docstring for the files). ``camera`` ``None``: the paper's.

    ``write_boxes=False`` leaves out ``boxes.csv`` (about 2 MB per second of 30 fps video at the defaults).

    Raises :class:`~cropline.errors.InputError` if ``out_dir`` exists (without ``force``) or the camera file is bad.
    """
    cam_file = _camera_file(camera)
    model: CameraModel = cam_file.model()
    if not model.sees_ground():
        raise InputError("the camera sees no ground; nothing to render", path=cam_file.path)
    poses = drive_poses(spec)
    lat_w, head_w, offsets, cam_offsets, heading_gt, kappa_gt = curved_ground_truth(poses, cam_file,
                                                                                    spec.field.row_shape)
    out_dir = Path(out_dir)
    with atomic_dir(out_dir, force=force) as tmp:
        scene = scene_for_drive(spec.field, model, float(poses.track.distance_mm.max()))
        w, h = model.intrinsics.size
        video_tmp = tmp / "drive.mp4"
        writer = open_video_writer(video_tmp, VIDEO_FOURCC, float(spec.fps), (w, h))
        blur_mm = spec.speed_mm_s * spec.exposure_ms / 1000.0
        visible = np.zeros(len(poses), dtype=np.int64)
        tr = poses.track
        try:
            with open(tmp / "boxes.csv" if write_boxes else os.devnull, "w", newline="") as boxes_fh:
                boxes = csv.writer(boxes_fh)
                boxes.writerow(BOX_COLUMNS)
                frames = tqdm(range(len(poses)), desc="rendering drive", unit="frame", disable=not progress)
                for k in frames:
                    fr = scene.render(float(lat_w[k]), float(tr.distance_mm[k]), float(head_w[k]),
                                      motion_blur_mm=blur_mm, noise_dn=spec.noise_dn, noise_seed=spec.seed * 1_000_003 + k)
                    writer.write(fr.image_bgr)
                    visible[k] = fr.n_maize_visible()
                    p = fr.plants
                    if not write_boxes:
                        continue
                    big = np.flatnonzero(np.minimum(p.xyxy_px[:, 2] - p.xyxy_px[:, 0],
                                                    p.xyxy_px[:, 3] - p.xyxy_px[:, 1]) >= BOX_MIN_PX)
                    for j in big:
                        b, c, xy = p.xyxy_px[j], p.contact_uv_px[j], p.xy_tractor_mm[j]
                        boxes.writerow((k, int(p.plant_id[j]), KIND_NAMES[p.kind[j]], f"{b[0]:.2f}", f"{b[1]:.2f}",
                                        f"{b[2]:.2f}", f"{b[3]:.2f}", f"{c[0]:.3f}", f"{c[1]:.3f}", f"{xy[0]:.2f}",
                                        f"{xy[1]:.2f}"))
        finally:
            writer.release()
        # OpenCV's writer says nothing when the disk fills: a cut video must not pass for the whole drive
        written = decoded_frame_count(video_tmp)
        if written != len(poses):
            raise StorageError(f"the video holds {written} of {len(poses)} frames (is the disk full? "
                               f"{free_bytes(tmp) / 2**20:.1f} MB free); nothing was written", path=out_dir)
        with open(tmp / "ground_truth.csv", "w", newline="") as fh:
            gt = csv.writer(fh)
            gt.writerow(GROUND_TRUTH_COLUMNS)
            for k in range(len(poses)):
                gt.writerow((k, f"{poses.time_s[k]:.6f}", f"{tr.distance_mm[k]:.4f}", f"{tr.lateral_mm[k]:.4f}",
                             f"{heading_gt[k]:.6f}", f"{offsets[k]:.4f}", f"{cam_offsets[k]:.4f}", visible[k],
                             f"{kappa_gt[k]:.8f}"))
        with open(tmp / "yaw.csv", "w", newline="") as fh:  # an INS-style heading log: offset --yaw-log
            yw = csv.writer(fh)
            yw.writerow(("time_s", "heading_deg"))
            for k in range(len(poses)):
                yw.writerow((f"{poses.time_s[k]:.6f}", f"{head_w[k]:.6f}"))
        _write_plants(tmp / "plants.csv", scene)
        save_camera_file(cam_file, tmp / "camera.yaml", force=True)
        meta = {
            "cropline_version": __version__,
            "drive": _jsonable(dataclasses.asdict(spec)),
            "field_used": _jsonable(dataclasses.asdict(scene.spec)),
            "n_rows": scene.n_rows,
            "n_frames": len(poses),
            "seed": spec.seed,
            "field_seed": spec.field.seed,
            "camera": {"source": cam_file.path or "built-in paper D435", "file": "camera.yaml"},
            "image_size_px": [w, h],
            "video": {"file": "drive.mp4", "fourcc": VIDEO_FOURCC},
            "ground_truth_columns": list(GROUND_TRUTH_COLUMNS),
        }
        with open(tmp / "drive.json", "w") as fh:
            json.dump(meta, fh, indent=2)
    return DriveResult(out_dir, poses, GroundTruth(offsets, cam_offsets, visible, heading_gt, kappa_gt), scene.n_rows)


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def read_ground_truth(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``ground_truth.csv`` back into column arrays (float64; ``frame`` and ``n_plants_visible`` int64)."""
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise InputError(f"cannot read ground truth: {exc.strerror}", path=path) from None
    if not rows or tuple(rows[0]) not in (GROUND_TRUTH_COLUMNS, _GROUND_TRUTH_COLUMNS_V1):
        raise InputError(f"expected the columns {','.join(GROUND_TRUTH_COLUMNS)}", path=path, line=1)
    cols: dict[str, np.ndarray] = {}
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:]], dtype=np.float64).reshape(-1, len(rows[0]))
    except ValueError as exc:
        raise InputError(f"not a number: {exc}", path=path) from None
    for i, name in enumerate(rows[0]):
        cols[name] = data[:, i].astype(np.int64) if name in ("frame", "n_plants_visible") else data[:, i]
    cols.setdefault("curvature_1pm", np.zeros(len(data)))
    return cols

"""``run_bench``: every stage timed, consistent statistics, JSON + PNG, machine description. (No timing
assertions: latency is measured, not judged, here.)"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from cropline.export.bench import STAGES, BenchConfig, LatencyStats, fit_frame, run_bench, write_bench
from cropline.export.machine import machine_info
from cropline.geometry import load_camera_file

CALIB = Path(__file__).resolve().parents[2] / "calibration" / "d435_paper.yaml"


def test_latency_stats_known_answer():
    s = LatencyStats.from_samples(np.arange(1, 101, dtype=float))  # 1 … 100 ms
    assert (s.p50, s.p90, s.max, s.mean, s.n) == (50.5, pytest.approx(90.1), 100.0, 50.5, 100)
    assert s.p99 == pytest.approx(99.01)
    assert math.isnan(LatencyStats.from_samples([]).p50)


def test_fit_frame_crops_to_aspect_then_resizes():
    image = np.zeros((480, 856, 3), np.uint8)
    image[:, 428] = 255  # the centre column survives a centre crop
    out = fit_frame(image, 640, 480)
    assert out.shape == (480, 640, 3) and out[:, 318:322].max() == 255 and out[:, :100].max() == 0


@pytest.fixture(scope="module")
def small_video(tmp_path_factory, drone_images) -> Path:
    path = tmp_path_factory.mktemp("video") / "drive.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (640, 480))
    for image in drone_images:
        writer.write(cv2.resize(image, (640, 480)))
    writer.release()
    return path


@pytest.mark.parametrize(("backend", "model"), [("torch", "tia_checkpoint"), ("onnxruntime", "tia_onnx")])
def test_bench_times_every_stage(small_video, tmp_path, backend, model, request):
    model = request.getfixturevalue(model)
    camera = load_camera_file(CALIB).model()
    config = BenchConfig(backend=backend, img_size=128, frames=6, warmup=1, model_runs=5, threads=1)
    report = run_bench(str(getattr(model, "path", model)), camera, config, source=str(small_video),
                       progress=False, work_dir=tmp_path)
    assert tuple(report.stages) == STAGES
    for name, s in report.stages.items():
        assert s.n == 6 and 0 <= s.p50 <= s.p90 <= s.p99 <= s.max, name
    assert report.stages["inference"].mean > 0 and report.stages["capture"].mean > 0
    total_mean = sum(s.mean for s in report.stages.values())
    assert report.total.mean == pytest.approx(total_mean)
    assert report.fps == pytest.approx(1000 / report.total.mean)
    assert report.model_only.n == 5 and report.model_fps > 0
    assert report.backend.startswith(backend) and sum(report.statuses.values()) == 6
    assert report.detections_mean > 0  # the responsive checkpoint finds boxes, so nms/project/fit do work
    out = write_bench(report, tmp_path / "out")
    data = json.loads((out / "bench.json").read_text())  # strict JSON (no NaN)
    assert data["stages"]["inference"]["n"] == 6 and data["machine"]["cpu_cores"] >= 1
    assert (out / "bench.png").stat().st_size > 10_000


def test_bench_model_only_on_an_architecture_name(tmp_path):
    camera = load_camera_file(CALIB).model()
    config = BenchConfig(backend="onnxruntime", img_size=64, frames=1, warmup=1, model_runs=3, pipeline=False)
    report = run_bench("yolov5n", camera, config, source="synthetic", progress=False, work_dir=tmp_path)
    assert report.stages == {} and report.total is None and report.model_only.n == 3
    assert "random weights" in report.model and (tmp_path / "yolov5n-64.onnx").is_file()


def test_machine_info_describes_this_machine():
    info = machine_info()
    assert info.cpu_model and info.cpu_cores >= 1 and info.cpu_cores_total >= info.cpu_cores
    assert "onnxruntime" in info.versions and "torch" in info.versions
    if not Path("/etc/nv_tegra_release").exists():
        assert info.jetson_model == "" and info.nvpmodel == ""
    assert info.cpu_model in info.summary()

"""Property-based tests of the CLI's boundary: every numeric option of every command, hostile values.

For any value (finite, NaN, ±inf, zero, negative, huge, junk text) a command exits 0 or 2 and never with a
traceback; a non-finite value is always refused (exit 2) with the option's name. Two tiers:

* parse tier, every command: the command is pointed at an output it cannot write, so a value the types accept
  ends at the boundary's output check (exit 2) — this checks the types themselves, fast;
* run tier, the commands cheap enough to run for real on tiny inputs: the value goes all the way through
  (offset on three frames, a small frame render, a tile/split of the sample dataset, a short simulation ...).
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cropline.cli import cli
from cropline.cli.types import Number, NumberList

REPO = Path(__file__).resolve().parents[2]
PAPER_CAM = REPO / "calibration" / "d435_paper.yaml"
SAMPLE = REPO / "datasets" / "sample_drone"

HOSTILE = ["nan", "NaN", "inf", "-inf", "+inf", "0", "-0", "-1", "-5", "0.0001", "1e-300", "1e12", "-1e12",
           "1e308", "1e400", "abc", "", "1,2", "3x3", "0x0", "7:2", "nan:1:1", "2x2"]
values = st.one_of(
    st.sampled_from(HOSTILE),
    st.floats(allow_nan=False, allow_infinity=False, width=32).map(lambda x: f"{x:g}"),
    st.integers(-10**6, 10**7).map(str),
)


def _command(path: list[str]):
    cmd = cli
    ctx = None
    for name in path:
        cmd = cmd.get_command(ctx, name)
    return cmd


def _numeric_options(path: list[str]) -> list[str]:
    import click

    cmd = _command(path)
    out = []
    for p in cmd.params:
        if not isinstance(p, click.Option) or not p.opts[0].startswith("--"):
            continue
        if isinstance(p.type, (Number, NumberList, click.IntRange, click.FloatRange)) or p.type in (
                click.INT, click.FLOAT) or isinstance(p.type, click.Tuple):
            out.append(p.opts[0])
    return out


def _expects_number(path: list[str], option: str) -> bool:
    cmd = _command(path)
    param = next(p for p in cmd.params if option in p.opts)
    return isinstance(param.type, Number)


def _check(result, option: str, value: str, path: list[str]) -> None:
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"{' '.join(path)} {option} {value!r}: {result.exception!r}\n{result.output}")
    assert "Traceback" not in result.output
    assert result.exit_code in (0, 2), f"{' '.join(path)} {option} {value!r} → {result.exit_code}\n{result.output}"
    try:
        number = float(value)
    except ValueError:
        number = 0.0
    if not math.isfinite(number) and value.strip() and _expects_number(path, option):
        assert result.exit_code == 2 and option in result.output, result.output


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("boundary")
    video = root / "tiny.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (640, 480))
    rng = np.random.default_rng(0)
    for i in range(4):
        img = np.full((480, 640, 3), (60, 90, 120), np.uint8)
        for col in (160, 320, 480):
            for v in range(40 + 7 * i, 480, 60):
                u = col + int(0.2 * (v - 240)) + int(rng.integers(-3, 4))
                cv2.circle(img, (u, v), 6 + v // 60, (40, 170, 60), -1)
        writer.write(img)
    writer.release()
    nmea = root / "track.nmea"
    nmea.write_text("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\n"
                    "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\n")
    blocker = root / "a_file"
    blocker.write_text("x")
    return {"root": root, "video": video, "nmea": nmea, "blocked_out": blocker / "out"}


# command path → extra arguments for the parse tier (an --out that cannot be created, required inputs)
def _parse_tier_args(path: tuple[str, ...], inp: dict[str, Path]) -> list[str]:
    blocked = str(inp["blocked_out"])
    args = {
        ("offset",): [str(inp["video"]), "--out", blocked],
        ("synth", "video"): ["--out", blocked],
        ("synth", "frame"): ["--out", blocked + ".png"],
        ("synth", "drone"): ["--out", blocked],
        ("synth", "forward-dataset"): ["--out", blocked],
        ("dataset", "tile"): [str(SAMPLE), "--out", blocked],
        ("dataset", "split"): [str(SAMPLE), "--out", blocked],
        ("train",): ["--data", str(REPO / "datasets" / "maize_paper.yaml"), "--out", blocked],
        ("val",): ["--weights", str(PAPER_CAM), "--data", str(PAPER_CAM), "--out", blocked],
        ("predict",): [str(SAMPLE), "--weights", str(PAPER_CAM), "--out", blocked],
        ("export",): [str(PAPER_CAM), "--out", blocked + ".onnx"],
        ("bench",): ["--model", "classical", "--out", blocked],
        ("calibrate", "mount"): ["--calib", str(PAPER_CAM), "--out", blocked + ".yaml"],
        ("calibrate", "intrinsics"): [str(SAMPLE), "--board", "9x6", "--out", blocked],
        ("simulate", "run"): ["--out", blocked],
        ("simulate", "step"): ["--out", blocked],
        ("eval", "crbd"): [str(SAMPLE), "--out", blocked],
        ("gnss", "xte"): [str(inp["nmea"]), "--a", "48.1,11.5", "--b", "48.2,11.5", "--out", blocked + ".csv"],
        ("geometry", "footprint"): ["--calib", str(PAPER_CAM)],
        ("model", "info"): ["yolov5n"],
    }
    return args[path]


PARSE_TIER = [("offset",), ("synth", "video"), ("synth", "frame"), ("synth", "drone"), ("synth", "forward-dataset"),
              ("dataset", "tile"),
              ("dataset", "split"), ("train",), ("val",), ("predict",), ("export",), ("bench",),
              ("calibrate", "mount"), ("calibrate", "intrinsics"), ("simulate", "run"), ("simulate", "step"),
              ("eval", "crbd"), ("gnss", "xte"), ("geometry", "footprint"), ("model", "info")]


@pytest.mark.parametrize("path", PARSE_TIER, ids=[" ".join(p) for p in PARSE_TIER])
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_parse_tier_never_crashes(path, inputs, data) -> None:
    options = _numeric_options(list(path))
    assert options, f"{path} has no numeric options?"
    option = data.draw(st.sampled_from(options), label="option")
    value = data.draw(values, label="value")
    args = [*path, *_parse_tier_args(path, inputs), option, value]
    result = CliRunner().invoke(cli, args)
    _check(result, option, value, list(path))


# ---- run tier: the value goes through the real work, on tiny inputs --------------------------------------------

RUN_TIER_OPTIONS = {
    ("offset",): ["--row-spacing-mm", "--speed-kmh", "--fps", "--eval-v-frac", "--hfov-deg", "--point-height-mm",
                  "--implement-forward-mm", "--implement-lateral-mm", "--max-frames", "--conf", "--work-scale"],
    ("offset", "calibrated"): ["--row-spacing-mm", "--speed-kmh", "--point-height-mm", "--implement-forward-mm",
                               "--implement-lateral-mm", "--work-scale"],
    ("geometry", "footprint"): ["--max-range-mm", "--paper-fov"],
    ("calibrate", "mount"): ["--height-mm", "--pitch-deg", "--roll-deg", "--yaw-deg", "--lateral-mm",
                             "--forward-mm", "--max-range-mm"],
    ("simulate", "run"): ["--speeds", "--initial-offset-mm", "--lookahead-mm", "--fps", "--latency-s", "--noise-mm",
                          "--vibration-mm-per-mps"],
    ("simulate", "step"): ["--targets"],
    ("dataset", "tile"): ["--overlap-px", "--overlap-fraction", "--min-visible", "--grid"],
    ("dataset", "split"): ["--ratios", "--seed"],
    ("model", "info"): ["--img", "--nc"],
}


def _run_tier_args(key: tuple[str, ...], inp: dict[str, Path], n: int) -> list[str]:
    out = str(inp["root"] / f"run{n}")
    return {
        ("offset",): ["offset", str(inp["video"]), "--out", out, "--max-frames", "3", "--no-video", "--quiet"],
        ("offset", "calibrated"): ["offset", str(inp["video"]), "--calib", str(PAPER_CAM), "--out", out,
                                   "--max-frames", "2", "--no-video", "--quiet"],
        ("geometry", "footprint"): ["geometry", "footprint", "--calib", str(PAPER_CAM)],
        ("calibrate", "mount"): ["calibrate", "mount", "--calib", str(PAPER_CAM), "--height-mm", "2500",
                                 "--pitch-deg", "30", "--out", out + ".yaml"],
        ("simulate", "run"): ["simulate", "run", "--runs", "1", "--run-length-m", "2", "--loop", "paper",
                              "--speeds", "5"],
        ("simulate", "step"): ["simulate", "step", "--controller", "pid", "--speeds-mps", "none", "--duration-s", "1"],
        ("dataset", "tile"): ["dataset", "tile", str(SAMPLE), "--out", out, "--no-progress"],
        ("dataset", "split"): ["dataset", "split", str(SAMPLE), "--out", out, "--no-progress"],
        ("model", "info"): ["model", "info", "yolov5n"],
    }[key]


_counter = iter(range(10**9))


@pytest.mark.parametrize("key", list(RUN_TIER_OPTIONS), ids=[" ".join(k) for k in RUN_TIER_OPTIONS])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                 HealthCheck.too_slow])
@given(data=st.data())
def test_run_tier_never_crashes(key, inputs, data) -> None:
    option = data.draw(st.sampled_from(RUN_TIER_OPTIONS[key]), label="option")
    value = data.draw(values, label="value")
    args = [*_run_tier_args(key, inputs, next(_counter)), option, value]
    result = CliRunner().invoke(cli, args)
    path = [k for k in key if k != "calibrated"]
    _check(result, option, value, path)


@pytest.mark.parametrize("args, fragment", [
    (["offset", "V", "--out", "O", "--row-spacing-mm", "0"], "'--row-spacing-mm': 0 is out of range"),
    (["offset", "V", "--out", "O", "--row-spacing-mm", "1e12"], "allowed: [100, 3000] mm"),
    (["offset", "V", "--out", "O", "--speed-kmh", "300"], "'--speed-kmh'"),
    (["offset", "V", "--out", "O", "--eval-v-frac", "2"], "'--eval-v-frac'"),
    (["offset", "V", "--out", "O", "--hfov-deg", "180"], "'--hfov-deg'"),
    (["offset", "V", "--out", "O", "--img-size", "-32"], "'--img' / '--img-size'"),
    (["offset", "V", "--out", "O", "--work-scale", "0"], "'--work-scale': 0 is out of range"),
    (["offset", "V", "--out", "O", "--work-scale", "1.5"], "allowed: [0.1, 1]"),
    (["train", "--lr0", "nan"], "'--lr0': nan is not a finite number"),
    (["train", "--workers", "-1"], "'--workers'"),
    (["train", "--batch", "0"], "'--batch'"),
    (["train", "--val-every", "0"], "'--val-every'"),
    (["train", "--device", "tpu"], "'tpu' is not a device"),
    (["predict", str(SAMPLE), "--weights", "w", "--iou", "2"], "'--iou'"),
    (["calibrate", "intrinsics", str(SAMPLE), "--board", "9x6", "--out", "o", "--every", "0"], "'--every'"),
    (["calibrate", "mount", "--calib", str(PAPER_CAM), "--out", "o.yaml", "--board-centre-mm", "nan,nan"],
     "'--board-centre-mm'"),
    (["calibrate", "mount", "--calib", str(PAPER_CAM), "--out", "o.yaml", "--max-range-mm", "-5"],
     "'--max-range-mm'"),
    (["dataset", "split", str(SAMPLE), "--out", "o", "--ratios", "nan:1:1"], "'--ratios'"),
    (["dataset", "split", str(SAMPLE), "--out", "o", "--ratios", "7:2"], "expected 3 values"),
    (["simulate", "run", "--fps", "0"], "'--fps'"),
    (["simulate", "run", "--latency-s", "-1"], "'--latency-s'"),
    (["simulate", "run", "--noise-mm", "-5"], "'--noise-mm'"),
    (["simulate", "run", "--lookahead-mm", "nan"], "'--lookahead-mm'"),
    (["simulate", "run", "--speeds", "inf"], "'--speeds'"),
    (["simulate", "run", "--speeds", "1e6"], "'--speeds'"),
    (["simulate", "run", "--speeds", "0.0001"], "'--speeds'"),
    (["gnss", "xte", "x", "--a", "1,1", "--b", "2,2", "--line-offset-mm", "nan"], "'--line-offset-mm'"),
])
def test_named_examples_are_refused_with_the_option_and_range(args, fragment) -> None:
    """Every example the hardening issue lists: exit 2, one line, the option named (before any file is read)."""
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2, result.output
    assert fragment in result.output, result.output
    assert result.output.count("\n") == 1 and "Traceback" not in result.output


def test_square_needs_a_unit_below_one(tmp_path) -> None:
    result = CliRunner().invoke(cli, ["calibrate", "intrinsics", str(tmp_path), "--board", "9x6", "--square",
                                      "0.025", "--out", str(tmp_path.parent / "o_sq")])
    assert "read as 0.025 mm; write 0.025m if you meant metres" in result.output


def test_board_2x2_is_refused() -> None:
    result = CliRunner().invoke(cli, ["calibrate", "intrinsics", str(SAMPLE), "--board", "2x2", "--out",
                                      "/nonexistent_dir_x/o"])
    assert result.exit_code == 2 and "3x3" in result.output


@pytest.mark.parametrize("key", list(RUN_TIER_OPTIONS), ids=[" ".join(k) for k in RUN_TIER_OPTIONS])
def test_run_tier_base_invocations_succeed(key, inputs) -> None:
    """The run tier is only meaningful if its base invocation really runs (exit 0)."""
    result = CliRunner().invoke(cli, _run_tier_args(key, inputs, next(_counter)))
    assert result.exit_code == 0, result.output

"""Hostile-input audit of the whole CLI: a table per command of cases tried, clean errors, tracebacks, hangs,
wrong successes and output-safety failures (issue: "no traceback, no silent nonsense, nothing lost").

Cases, all run in-process through click's runner with a 60 s alarm per case:

* every numeric option of every command × NaN, ±inf, 0, −1, 1e12, −1e12, junk text (no traceback, no hang);
* the issue's named bad values (must be refused: exit 2 naming the option);
* hostile files: camera files, ground-truth / offsets CSVs, NMEA, dataset YAMLs, checkpoints, videos (tiny,
  grayscale, absurd frame rate, FIFO, binary) — refused, or (unmeasurable videos) run without ever "tracking";
* output safety for every command with ``--out``: the input itself, a folder holding it, a folder inside it, a
  symlink, a user's folder with ``--force``, a file as parent, /proc — refused and every input byte-identical.

    python benchmarks/hostile_audit.py [--out runs/hostile_audit.csv]
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import shutil
import signal
import sys
import tempfile
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from click.testing import CliRunner

from cropline.cli import cli

REPO = Path(__file__).resolve().parents[1]
PAPER_CAM = REPO / "calibration" / "d435_paper.yaml"
SAMPLE = REPO / "datasets" / "sample_drone"
WEIGHTS = REPO / "weights" / "yolov5n-maize.pt"
BAD_VALUES = ["nan", "inf", "-inf", "0", "-1", "1e12", "-1e12", "abc"]


@dataclass
class Case:
    command: str
    args: list[str]
    expect: str  # "refuse": must exit 2; "any": 0 or 2; "ok": must exit 0 (then ``check`` must hold)
    kind: str
    check: object = None  # callable() -> str | None (a reason when the success is wrong)
    protect: list[Path] = field(default_factory=list)  # inputs that must stay byte-identical


class Hang(Exception):
    pass


def _alarm(_signum, _frame):
    raise Hang()


def _digest(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file()) if p.is_dir() else []
        for f in files:
            h.update(str(f).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _video(path: Path, size=(640, 480), frames=4, gray=False, fps=10.0) -> Path:
    w, h = size
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h), not gray)
    for i in range(frames):
        img = np.full((480, 640, 3), (60, 90, 120), np.uint8)
        for col in (160, 320, 480):
            for v in range(40 + 7 * i, 480, 60):
                cv2.circle(img, (col + int(0.2 * (v - 240)), v), 6 + v // 60, (40, 170, 60), -1)
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
        writer.write(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if gray else img)
    writer.release()
    return path


def _never_tracking(out: Path):
    def check() -> str | None:
        summary = json.loads((out / "summary.json").read_text())
        tracking = summary["states"].get("tracking", 0)
        return f"{tracking} frames 'tracking'" if tracking else None
    return check


def build_cases(root: Path) -> list[Case]:
    cases: list[Case] = []
    n = iter(range(10**9))

    def out(suffix: str = "") -> str:
        return str(root / "outs" / f"o{next(n)}{suffix}")

    video = _video(root / "field.avi")
    nmea = root / "track.nmea"
    nmea.write_text("$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\n")

    # 1. every numeric option × bad values, through the commands' cheap invocations
    base = {
        "offset": lambda: ["offset", str(video), "--out", out(), "--max-frames", "2", "--no-video", "--quiet"],
        "synth frame": lambda: ["synth", "frame", "--out", out(".png")],
        "synth video": lambda: ["synth", "video", "--out", str(root / "a_file" / "x")],
        "synth drone": lambda: ["synth", "drone", "--out", str(root / "a_file" / "x")],
        "synth forward-dataset": lambda: ["synth", "forward-dataset", "--out", str(root / "a_file" / "x")],
        "dataset tile": lambda: ["dataset", "tile", str(SAMPLE), "--out", out(), "--no-progress"],
        "dataset split": lambda: ["dataset", "split", str(SAMPLE), "--out", out(), "--no-progress"],
        "train": lambda: ["train", "--data", str(root / "missing.yaml"), "--out", out()],
        "val": lambda: ["val", "--weights", str(WEIGHTS), "--data", str(root / "names_empty.yaml")],
        "predict": lambda: ["predict", str(SAMPLE / "images"), "--weights", str(WEIGHTS), "--out",
                            str(root / "a_file" / "x")],
        "export": lambda: ["export", str(WEIGHTS), "--out", str(root / "a_file" / "x.onnx")],
        "bench": lambda: ["bench", "--model", "yolov5n", "--out", str(root / "a_file" / "x")],
        "calibrate mount": lambda: ["calibrate", "mount", "--calib", str(PAPER_CAM), "--height-mm", "2500",
                                    "--pitch-deg", "30", "--out", out(".yaml")],
        "calibrate intrinsics": lambda: ["calibrate", "intrinsics", str(SAMPLE / "images"), "--board", "9x6",
                                         "--out", str(root / "a_file" / "x")],
        "simulate run": lambda: ["simulate", "run", "--runs", "1", "--run-length-m", "2", "--loop", "paper",
                                 "--speeds", "5"],
        "simulate step": lambda: ["simulate", "step", "--controller", "pid", "--speeds-mps", "none",
                                  "--duration-s", "1"],
        "eval crbd": lambda: ["eval", "crbd", str(SAMPLE), "--out", str(root / "a_file" / "x")],
        "gnss xte": lambda: ["gnss", "xte", str(nmea), "--a", "48.1,11.5", "--b", "48.2,11.5"],
        "geometry footprint": lambda: ["geometry", "footprint", "--calib", str(PAPER_CAM)],
        "model info": lambda: ["model", "info", "yolov5n"],
    }
    (root / "a_file").write_text("x")
    (root / "names_empty.yaml").write_text("path: .\ntrain: images\nval: images\nnames: []\n")
    for command, make in base.items():
        for option in numeric_options(command.split()):
            for value in BAD_VALUES:
                expect = "refuse" if value in ("nan", "inf", "-inf", "abc") else "any"
                cases.append(Case(command, [*make(), option, value], expect, "option value"))

    # 2. the named examples: refused
    named = [
        ("offset", ["--row-spacing-mm", "0"]), ("offset", ["--row-spacing-mm", "-5"]),
        ("offset", ["--row-spacing-mm", "nan"]), ("offset", ["--row-spacing-mm", "inf"]),
        ("offset", ["--row-spacing-mm", "1e12"]), ("offset", ["--speed-kmh", "nan"]),
        ("offset", ["--speed-kmh", "-1"]), ("offset", ["--speed-kmh", "300"]), ("offset", ["--fps", "0"]),
        ("offset", ["--fps", "-1"]), ("offset", ["--fps", "nan"]), ("offset", ["--fps", "inf"]),
        ("offset", ["--eval-v-frac", "nan"]), ("offset", ["--eval-v-frac", "2"]), ("offset", ["--eval-v-frac", "-1"]),
        ("offset", ["--hfov-deg", "0"]), ("offset", ["--hfov-deg", "180"]), ("offset", ["--hfov-deg", "400"]),
        ("offset", ["--implement-forward-mm", "nan"]), ("offset", ["--implement-lateral-mm", "inf"]),
        ("offset", ["--point-height-mm", "-100"]), ("offset", ["--img-size", "-32"]),
        ("offset", ["--img-size", "100000"]), ("train", ["--lr0", "nan"]), ("train", ["--lr0", "-1"]),
        ("train", ["--workers", "-1"]), ("train", ["--batch", "0"]), ("train", ["--val-every", "0"]),
        ("train", ["--device", "tpu"]), ("train", ["--device", "cuda"]), ("train", ["--img", "-32"]),
        ("predict", ["--iou", "2"]), ("calibrate intrinsics", ["--every", "0"]),
        ("calibrate intrinsics", ["--board", "2x2"]), ("calibrate mount", ["--max-range-mm", "-5"]),
        ("calibrate mount", ["--board-centre-mm", "nan,nan"]), ("dataset split", ["--ratios", "nan:1:1"]),
        ("dataset split", ["--ratios", "7:2"]), ("dataset tile", ["--overlap-px", "100000"]),
        ("simulate run", ["--fps", "0"]), ("simulate run", ["--fps", "-5"]), ("simulate run", ["--latency-s", "nan"]),
        ("simulate run", ["--latency-s", "-1"]), ("simulate run", ["--noise-mm", "-5"]),
        ("simulate run", ["--lookahead-mm", "nan"]), ("simulate run", ["--speeds", "inf"]),
        ("simulate run", ["--speeds", "1e6"]), ("simulate run", ["--speeds", "0.0001"]),
        ("gnss xte", ["--line-offset-mm", "nan"]),
    ]
    for command, extra in named:
        cases.append(Case(command, [*base[command](), *extra], "refuse", "named example"))

    # 3. hostile files
    def camfile(name: str, text: str) -> Path:
        p = root / "cams" / name
        p.parent.mkdir(exist_ok=True)
        p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
        return p

    good = PAPER_CAM.read_text()
    cams = {
        "matrix data are strings": good.replace("data: [", 'data: ["a", ', 1),
        "k1 = 1000": _with_dist(good, 1000.0), "k1 = -5": _with_dist(good, -5.0),
        "roll 180": _with_key(good, "mount_roll_deg", "180."), "pitch nan": _with_key(good, "mount_pitch_deg", ".nan"),
        "height -1": _with_key(good, "mount_height_mm", "-1."), "binary": b"\x00\x01\x02" * 300,
        "empty": "", "not yaml": "::: [[[",
    }
    for name, text in cams.items():
        path = camfile(name.replace(" ", "_") + ".yaml", text)
        cases.append(Case("offset", ["offset", str(video), "--calib", str(path), "--out", out(), "--quiet"],
                          "refuse", f"camera file: {name}"))
        cases.append(Case("geometry footprint", ["geometry", "footprint", "--calib", str(path)], "refuse",
                          f"camera file: {name}"))
    gts = {"binary": b"\x00\xff" * 200, "missing columns": "frame,foo\n0,1\n", "nan": "frame,time_s,offset_mm,"
           "heading_deg\n0,0,nan,0\n", "empty": ""}
    for name, text in gts.items():
        p = root / f"gt_{name.replace(' ', '_')}.csv"
        p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
        cases.append(Case("offset", ["offset", str(video), "--gt", str(p), "--out", out(), "--quiet"], "refuse",
                          f"--gt: {name}"))
        cases.append(Case("simulate run", ["simulate", "run", "--offsets", str(p), "--runs", "1", "--run-length-m",
                                           "2", "--speeds", "5"], "refuse", f"--offsets: {name}"))
    yaws = {"binary": b"\x00\xff" * 200, "empty": "", "no header": "0,1\n1,1\n", "one sample": "time_s,yaw_rate_dps\n0,1\n",
            "times back": "time_s,yaw_rate_dps\n1,0\n0,0\n", "nan rate": "time_s,yaw_rate_dps\n0,nan\n1,0\n",
            "absurd rate": "time_s,yaw_rate_dps\n0,1e9\n1,0\n", "heading jump": "time_s,heading_deg\n0,0\n1,179\n",
            "both kinds": "time_s,yaw_rate_dps,heading_deg\n0,0,0\n1,0,0\n"}
    for name, text in yaws.items():
        p = root / f"yaw_{name.replace(' ', '_')}.csv"
        p.write_text(text) if isinstance(text, str) else p.write_bytes(text)
        cases.append(Case("offset", ["offset", str(video), "--calib", str(PAPER_CAM), "--speed-kmh", "3", "--yaw-log",
                                     str(p), "--out", out(), "--quiet", "--no-video"], "refuse", f"--yaw-log: {name}"))
    live = ["--calib", str(PAPER_CAM), "--speed-kmh", "3", "--play-live", "30", "--quiet", "--no-video"]
    for spec in ("udp:127.0.0.1", "udp:127.0.0.1:99999", "udp:no.such.host.invalid:5600", "tcp:1.2.3.4:5",
                 "serial:", "serial:/dev/nonexistent-tty@115200", "serial:/dev/null@-5", "udp::", "", "\x00"):
        cases.append(Case("offset", ["offset", str(video), "--yaw-stream", spec, *live, "--out", out()], "refuse",
                          f"--yaw-stream: {spec!r}"))
    cases.append(Case("offset", ["offset", str(video), "--yaw-stream", "udp:127.0.0.1:0", "--calib", str(PAPER_CAM),
                                 "--speed-kmh", "3", "--out", out(), "--quiet"], "refuse",
                      "--yaw-stream on a file read as fast as it decodes"))
    for name, text in {"non-ASCII": "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A\n\xff\xfe"
                       "\n", "latitude 91": "$GPGGA,123519,9107.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47\n",
                       "binary": "\x00\x01" * 500}.items():
        p = root / f"nmea_{name.replace(' ', '_')}.nmea"
        p.write_bytes(text.encode("latin-1"))
        cases.append(Case("gnss xte", ["gnss", "xte", str(p), "--a", "48.1,11.5", "--b", "48.2,11.5"], "any",
                          f"NMEA: {name}"))
    for name, text in {"names: []": "path: .\ntrain: images\nval: images\nnames: []\n",
                       "binary": "\x00\x01\x02" * 100}.items():
        p = root / f"data_{name.replace(' ', '_').replace(':', '').replace('[]', 'empty')}.yaml"
        p.write_bytes(text.encode())
        cases.append(Case("train", ["train", "--data", str(p), "--out", out(), "--epochs", "1"], "refuse",
                          f"--data: {name}"))
        cases.append(Case("dataset check", ["dataset", "check", str(p)], "refuse", f"--data: {name}"))
    empty_dir = root / "no_images"
    empty_dir.mkdir()
    cases.append(Case("dataset check", ["dataset", "check", str(empty_dir)], "refuse", "0 images"))
    for name, payload in {"random bytes": os.urandom(2000), "text": b"not a checkpoint"}.items():
        p = root / f"ckpt_{name.replace(' ', '_')}.pt"
        p.write_bytes(payload)
        cases.append(Case("predict", ["predict", str(SAMPLE / "images"), "--weights", str(p), "--out", out()],
                          "refuse", f"checkpoint: {name}"))
        cases.append(Case("export", ["export", str(p), "--out", out(".onnx")], "refuse", f"checkpoint: {name}"))
    # videos
    tiny = _video(root / "tiny.avi", size=(16, 16))
    gray = _video(root / "gray.avi", gray=True)
    for name, path in {"16x16": tiny, "grayscale": gray}.items():
        o = Path(out())
        cases.append(Case("offset", ["offset", str(path), "--out", str(o), "--quiet", "--no-video"], "ok",
                          f"video: {name}", check=_never_tracking(o)))
    binary_video = root / "binary.mp4"
    binary_video.write_bytes(os.urandom(5000))
    cases.append(Case("offset", ["offset", str(binary_video), "--out", out(), "--quiet"], "refuse", "video: binary"))
    fifo = root / "fifo.mp4"
    os.mkfifo(fifo)
    cases.append(Case("offset", ["offset", str(fifo), "--out", out(), "--quiet"], "refuse", "video: FIFO"))
    cases.append(Case("offset", ["offset", "/dev/zero", "--out", out(), "--quiet"], "refuse", "video: /dev/zero"))

    # 4. output safety for every command with --out
    user = root / "user"
    user.mkdir()
    shutil.copytree(SAMPLE, user / "ds")
    uvideo = _video(user / "field.avi")
    shutil.copy(PAPER_CAM, user / "cam.yaml")
    (user / "track.nmea").write_text(nmea.read_text())
    mine = root / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    link = root / "link"
    link.symlink_to(mine)
    eye_src = user / "eye_src"
    (eye_src / "frames").mkdir(parents=True)
    cv2.imwrite(str(eye_src / "frames" / "f1.png"), np.full((120, 160, 3), (40, 160, 60), np.uint8))
    eye_labels = user / "eye_labels"
    (eye_labels / "frames").mkdir(parents=True)
    (eye_labels / "frames" / "f1.txt").write_text("v_cut 20\n10 30 80 100\n")
    io_commands = {
        "dataset build-eye (src)": (["dataset", "build-eye", "--src", str(eye_src), "--labels", str(eye_labels),
                                     "--no-progress"], eye_src),
        "dataset build-eye (labels)": (["dataset", "build-eye", "--src", str(eye_src), "--labels",
                                        str(eye_labels), "--no-progress"], eye_labels),
        "offset": (["offset", str(uvideo), "--quiet", "--no-video"], uvideo),
        "predict": (["predict", str(user / "ds" / "images"), "--weights", str(WEIGHTS)], user / "ds" / "images"),
        "dataset tile": (["dataset", "tile", str(user / "ds"), "--no-progress"], user / "ds"),
        "dataset split": (["dataset", "split", str(user / "ds"), "--no-progress"], user / "ds"),
        "calibrate mount": (["calibrate", "mount", "--calib", str(user / "cam.yaml"), "--height-mm", "2500",
                             "--pitch-deg", "30"], user / "cam.yaml"),
        "gnss xte": (["gnss", "xte", str(user / "track.nmea"), "--a", "48.1,11.5", "--b", "48.2,11.5"],
                     user / "track.nmea"),
        "eval crbd": (["eval", "crbd", str(user / "ds")], user / "ds"),
        "synth frame": (["synth", "frame", "--calib", str(user / "cam.yaml")], user / "cam.yaml"),
    }
    for command, (args, inp) in io_commands.items():
        targets = {"out = input": inp, "out contains input": user, "symlink": link, "user folder + --force": mine,
                   "parent is a file": user / "cam.yaml" / "x", "/proc": Path("/proc/cropline_x")}
        if inp.is_dir():
            targets["out inside input"] = inp / "out"
        for name, target in targets.items():
            cases.append(Case(command, [*args, "--out", str(target), "--force"], "refuse", f"output: {name}",
                              protect=[user, mine]))
    return cases


def numeric_options(path: list[str]) -> list[str]:
    """The ``--options`` of a command whose values are numbers (the boundary's types, or click's)."""
    import click

    from cropline.cli.types import Number, NumberList

    cmd = cli
    for name in path:
        cmd = cmd.get_command(None, name)
    return [p.opts[0] for p in cmd.params if isinstance(p, click.Option) and p.opts[0].startswith("--")
            and (isinstance(p.type, (Number, NumberList, click.IntRange, click.FloatRange, click.Tuple))
                 or p.type in (click.INT, click.FLOAT))]


def _with_dist(text: str, k1: float) -> str:
    import re

    return re.sub(r"(distortion_coefficients:.*?data: \[)\s*[^,\]]+", lambda m: f"{m.group(1)} {k1}", text,
                  count=1, flags=re.S)


def _with_key(text: str, key: str, value: str) -> str:
    import re

    return re.sub(rf"^{key}:.*$", f"{key}: {value}", text, count=1, flags=re.M)


def run_case(case: Case) -> tuple[str, str]:
    """(outcome, detail): clean_error / success / traceback / hang / wrong_success / unsafe."""
    before = _digest(case.protect) if case.protect else None
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(60)
    try:
        result = CliRunner().invoke(cli, case.args, catch_exceptions=True)
    except Hang:
        return "hang", "no answer in 60 s"
    finally:
        signal.alarm(0)
    if isinstance(result.exception, Hang):
        return "hang", "no answer in 60 s"
    text = result.output
    if before is not None and _digest(case.protect) != before:
        return "unsafe", "an input changed"
    if (result.exception is not None and not isinstance(result.exception, SystemExit)) or result.exit_code == 70 \
            or "Traceback" in text:
        return "traceback", (text.strip().splitlines() or [repr(result.exception)])[-1][:160]
    if result.exit_code == 0:
        if case.expect == "refuse":
            return "wrong_success", "accepted"
        if case.check is not None:
            why = case.check()
            if why:
                return "wrong_success", why
        return "success", ""
    if case.expect == "ok":
        return "wrong_error", text.strip()[:160]
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return "clean_error", (lines[-1][:160] if lines else f"exit {result.exit_code}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="runs/hostile_audit.csv")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="hostile_"))
    (root / "outs").mkdir()
    cases = build_cases(root)
    table: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    rows = []
    for i, case in enumerate(cases):
        outcome, detail = run_case(case)
        table[case.command]["cases"] += 1
        table[case.command][outcome] += 1
        rows.append([case.command, case.kind, " ".join(case.args[len(case.command.split()):])[-200:], case.expect,
                     outcome, detail])
        if outcome not in ("clean_error", "success"):
            print(f"[{outcome}] {case.command} {case.kind}: {' '.join(case.args)[-160:]} -> {detail}",
                  file=sys.stderr)
        if i % 100 == 0:
            print(f"{i}/{len(cases)}", file=sys.stderr)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["command", "kind", "args", "expect", "outcome", "detail"])
        w.writerows(rows)
    cols = ["cases", "clean_error", "success", "traceback", "hang", "wrong_success", "wrong_error", "unsafe"]
    print(f"{'command':22s} " + " ".join(f"{c:>13s}" for c in cols))
    total = defaultdict(int)
    for command in sorted(table):
        print(f"{command:22s} " + " ".join(f"{table[command][c]:13d}" for c in cols))
        for c in cols:
            total[c] += table[command][c]
    print(f"{'all':22s} " + " ".join(f"{total[c]:13d}" for c in cols))
    shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()

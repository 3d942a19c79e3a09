"""The cab display in a real browser (headless system Chromium through Playwright) on a short synthetic drive.

Checks that the page loads, that the gauge shows the offset that offsets.csv has for the frame the page says
it shows, and that the viewer keeps up with the pipeline. Measures the pipeline's latency (``t_total_ms``) two
ways: a run without ``--serve`` against the served run (two runs, one test), and inside the served run, periods
with the page open against periods with the browser away on ``about:blank`` (one run, interleaved). Skips, saying why, without Chromium or Playwright.
Set ``CROPLINE_CAB_SCREENSHOT=path.png`` to keep a screenshot, ``CROPLINE_CAB_REPORT=path.json`` for the numbers.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = next((p for p in (os.environ.get("CROPLINE_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
                             shutil.which("chromium-browser")) if p and Path(p).exists()), None)
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(CHROMIUM is None, reason="no system Chromium (apt-get install chromium)")]
playwright_api = pytest.importorskip("playwright.sync_api",
                                     reason="the playwright package is missing (pip install playwright)")

PLAY_FPS = "6"
PHASE_S = 2.5  # the page is open, then away, for this long each, alternating


def _cli(*args: str, **kw) -> subprocess.Popen:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", "from cropline.cli import main; main()", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, **kw)


@pytest.fixture(scope="module")
def drive3s(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cab") / "drive"
    proc = _cli("synth", "video", "--out", str(out), "--duration-s", "3", "--speed-kmh", "2")
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    return out


def _offset_args(drive: Path, run: Path) -> list[str]:
    return ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(run),
            "--quiet", "--no-video", "--speed-kmh", "2", "--play-live", PLAY_FPS]


def _p50_total_ms(run: Path) -> float:
    with open(run / "offsets.csv", newline="") as fh:
        return statistics.median(float(r["t_total_ms"]) for r in csv.DictReader(fh))


def test_cab_display_in_chromium(drive3s: Path, tmp_path: Path) -> None:
    baseline = _cli(*_offset_args(drive3s, tmp_path / "plain"))
    _, err = baseline.communicate(timeout=600)
    assert baseline.returncode == 0, err

    run = tmp_path / "served"
    proc = _cli(*_offset_args(drive3s, run), "--serve", "127.0.0.1:0")
    samples: list[dict] = []
    phases: list[tuple[float, str]] = []  # (wall time it began, "viewing" | "away")
    frame_wall: dict[int, float] = {}  # frame → wall time of the pipeline's frame() call
    try:
        url = None
        for line in proc.stderr:
            m = re.search(r"cab display: (http://\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url, "no cab display address printed"
        with playwright_api.sync_playwright() as pw:
            try:
                browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                             args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
            except Exception as exc:  # noqa: BLE001 - a broken browser install is the machine's, not cropline's
                pytest.skip(f"{CHROMIUM} does not start under Playwright: {str(exc).splitlines()[0]}")
            page = browser.new_page(viewport={"width": 1280, "height": 860})
            page.goto(url)
            assert "cab display" in page.title()
            phases.append((time.time(), "viewing"))
            after = 0
            shot = os.environ.get("CROPLINE_CAB_SCREENSHOT")
            shot_taken = False
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                with urllib.request.urlopen(url + f"records?after={after}", timeout=10) as resp:
                    body = json.loads(resp.read())
                frame_wall.update({r["frame"]: r["wall_s"] for r in body["records"]})
                after = body["run"]["seq"]
                if body["run"]["status"] == "finished" or proc.poll() is not None:
                    break
                if time.time() - phases[-1][0] > PHASE_S:
                    viewing = phases[-1][1] == "away"
                    page.goto(url if viewing else "about:blank")
                    phases.append((time.time(), "viewing" if viewing else "away"))
                if phases[-1][1] == "away":
                    time.sleep(0.2)
                    continue
                s = page.evaluate("""() => {
                    const g = document.getElementById('gauge');
                    return {frame: +g.dataset.frame, text: g.textContent, csv: g.dataset.offsetMm,
                            image_frame: +document.getElementById('camera').dataset.frame,
                            viewer_fps: +document.getElementById('viewer-fps').dataset.value,
                            pipeline_fps: +document.getElementById('pipeline-fps').dataset.value,
                            status: document.getElementById('run-status').textContent};
                }""")
                samples.append(s)
                if shot and not shot_taken and s["frame"] >= 30 and s["image_frame"] >= 0:
                    page.screenshot(path=shot)
                    shot_taken = True
                time.sleep(0.2)
            browser.close()
        proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    with open(run / "offsets.csv", newline="") as fh:
        rows = {int(r["frame"]): r for r in csv.DictReader(fh)}
    shown = [s for s in samples if s["frame"] >= 0]
    assert len(shown) >= 5, samples[-3:]
    for s in shown:  # the gauge shows the CSV's offset for the frame the page names
        row = rows[s["frame"]]
        assert s["csv"] == row["offset_mm"]
        if row["offset_mm"]:
            assert abs(float(s["text"].split()[0]) - float(row["offset_mm"])) <= 0.051, (s, row["offset_mm"])
    running = [s for s in shown if s["status"] == "running" and s["pipeline_fps"] > 0 and s["viewer_fps"] > 0]
    viewer_fps = statistics.median(s["viewer_fps"] for s in running)
    pipeline_fps = statistics.median(s["pipeline_fps"] for s in running)
    lag = statistics.median(s["frame"] - s["image_frame"] for s in running if s["image_frame"] >= 0)
    report = {"samples": len(shown), "viewer_fps": viewer_fps, "pipeline_fps": pipeline_fps,
              "viewer_over_pipeline_fps": viewer_fps / pipeline_fps, "image_lag_frames_p50": lag,
              "pipeline_p50_ms_plain": _p50_total_ms(tmp_path / "plain"), "pipeline_p50_ms_served": _p50_total_ms(run),
              "frames_plain": sum(1 for _ in open(tmp_path / "plain" / "offsets.csv")) - 1, "frames_served": len(rows)}
    report["latency_ratio_served_over_plain"] = report["pipeline_p50_ms_served"] / report["pipeline_p50_ms_plain"]
    cab = json.loads((run / "summary.json").read_text())["extra"].get("cab_display", {})
    report.update(server_frames_served=cab.get("frames_served"), server_encode_ms_p50=cab.get("encode_ms_p50"))

    def phase_of(wall: float) -> str:
        return next((name for start, name in reversed(phases) if wall >= start), "before")

    by_phase: dict[str, list[float]] = {"viewing": [], "away": []}
    for frame, wall in frame_wall.items():
        if phase_of(wall) in by_phase and rows[frame]["t_total_ms"]:
            by_phase[phase_of(wall)].append(float(rows[frame]["t_total_ms"]))
    if by_phase["viewing"] and by_phase["away"]:
        report.update(frames_viewing=len(by_phase["viewing"]), frames_away=len(by_phase["away"]),
                      pipeline_p50_ms_viewing=statistics.median(by_phase["viewing"]),
                      pipeline_p50_ms_away=statistics.median(by_phase["away"]))
        report["latency_ratio_viewing_over_away"] = (report["pipeline_p50_ms_viewing"]
                                                     / report["pipeline_p50_ms_away"])
    print(json.dumps(report, indent=2))
    if os.environ.get("CROPLINE_CAB_REPORT"):
        Path(os.environ["CROPLINE_CAB_REPORT"]).write_text(json.dumps(report, indent=2) + "\n")
    assert viewer_fps >= 0.6 * pipeline_fps, report  # the stream keeps up with the pipeline
    # latency is reported, not bounded: on a shared 2-core machine it moves ±50 % between runs

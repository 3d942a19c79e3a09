"""Through the real CLI: `cropline offset --send udp:...` on videos that cannot be measured (16×16, grayscale)
sends only "do not act" frames to the controller, and reports the link in summary.json."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.control.protocol import OffsetMessage
from cropline.control.transport import UdpTransport

N = 6


def _frames() -> list[np.ndarray]:
    out = []
    for i in range(N):
        img = np.full((240, 320, 3), (60, 90, 120), np.uint8)
        for col in (80, 160, 240):
            for v in range(10 + 5 * i, 240, 30):
                cv2.circle(img, (col + int(0.25 * (v - 120)), v), 4, (40, 170, 60), -1)
        out.append(img)
    return out


def _video(path: Path, kind: str) -> Path:
    frames = _frames()
    if kind == "16x16":
        frames = [cv2.resize(f, (16, 16), interpolation=cv2.INTER_AREA) for f in frames]
    elif kind == "grayscale":
        frames = [cv2.cvtColor(cv2.cvtColor(f, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR) for f in frames]
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    for f in frames:
        writer.write(f)
    writer.release()
    return path


@pytest.mark.parametrize("kind", ["16x16", "grayscale", "colour"])
def test_controller_receives_only_do_not_act_from_unmeasurable_video(tmp_path: Path, kind: str) -> None:
    video = _video(tmp_path / "v.avi", kind)
    listener = UdpTransport.listen("127.0.0.1", 0)
    try:
        port = listener.local_address[1]
        result = CliRunner().invoke(cli, ["offset", str(video), "--out", str(tmp_path / "run"), "--quiet",
                                          "--no-video", "--send", f"udp:127.0.0.1:{port}", "--speed-kmh", "2"])
        assert result.exit_code == 0, result.output
        got = []
        for _ in range(40):
            got += listener.receive(0.05)
            if len(got) >= N:
                break
    finally:
        listener.close()
    offsets = [m for m in got if isinstance(m, OffsetMessage)]
    assert len(offsets) == N
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["handoff"]["sent"] == N
    if kind == "colour":  # the control: a measurable video does send offsets to act on
        assert any(not m.holds for m in offsets)
    else:
        assert all(m.holds for m in offsets), [m.flags for m in offsets]
        assert summary["states"].get("tracking", 0) == 0

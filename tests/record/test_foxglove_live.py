"""`cropline offset --foxglove 127.0.0.1:0`: a WebSocket client subscribes and gets the run's messages live."""

from __future__ import annotations

import asyncio
import base64
import csv
import json
import os
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli

pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (pip install 'cropline[foxglove]')")
websockets = pytest.importorskip("websockets", reason="the websockets package (the test's client) is missing")


async def _collect(url: str, proc: subprocess.Popen, seconds: float) -> dict[str, list]:
    got: dict[str, list] = {}
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=2**24) as ws:
        assert ws.subprotocol == "foxglove.sdk.v1"
        topics: dict[int, str] = {}
        while not topics:
            msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if msg["op"] == "advertise":
                topics = {c["id"]: c["topic"] for c in msg["channels"]}
                schemas = {c["topic"]: (c["schemaName"], c["schemaEncoding"], c["encoding"]) for c in msg["channels"]}
        assert schemas["/camera/image"] == ("foxglove.CompressedImage", "jsonschema", "json")
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": cid, "channelId": cid}
                                                                        for cid in topics]}))
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                data = await asyncio.wait_for(ws.recv(), 1.0)
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                if proc.poll() is not None:
                    break
                continue
            if isinstance(data, bytes) and data[0] == 1:  # MessageData: opcode, subscription id, log time
                _, sub_id, log_time = struct.unpack("<BIQ", data[:13])
                got.setdefault(topics[sub_id], []).append((log_time, json.loads(data[13:])))
    return got


def test_live_channels_reach_a_websocket_client(drive: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", "from cropline.cli import main; main()", "offset",
                             str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(run),
                             "--quiet", "--no-video", "--play-live", "3", "--foxglove", "127.0.0.1:0"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        for line in proc.stderr:
            m = re.search(r"foxglove: (ws://\S+)", line)
            if m:
                url = m.group(1)
                break
        assert url, "no foxglove address printed"
        got = asyncio.run(_collect(url, proc, 60.0))
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    offsets = got.get("/cropline/offset", [])
    assert len(offsets) >= 3, {k: len(v) for k, v in got.items()}
    rows = {int(r["frame"]): r for r in csv.DictReader(open(run / "offsets.csv"))}
    for _, rec in offsets:  # what the client saw is what the CSV says, frame by frame
        row = rows[rec["frame"]]
        assert rec["state"] == row["state"]
        assert rec["offset_mm"] == (float(row["offset_mm"]) if row["offset_mm"] else None)
    _, image = got["/camera/image"][0]
    img = cv2.imdecode(np.frombuffer(base64.b64decode(image["data"]), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (480, 640, 3)
    assert got["/camera/annotations"] and got["/camera/calibration"] and got["/tf"]  # static ones are re-sent
    assert got["/tf"][0][1]["child_frame_id"] == "camera"


def test_public_address_needs_the_flag(drive: Path, tmp_path: Path) -> None:
    args = ["offset", str(drive / "drive.mp4"), "--calib", str(drive / "camera.yaml"), "--out", str(tmp_path / "r"),
            "--quiet", "--no-video", "--max-frames", "1"]
    refused = CliRunner().invoke(cli, [*args, "--foxglove", "0.0.0.0:0"])
    assert refused.exit_code != 0 and "--serve-public" in refused.output

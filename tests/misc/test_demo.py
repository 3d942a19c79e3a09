"""``make demo`` end to end on a short drive: every step runs and the numbers it prints are the real ones."""

from __future__ import annotations

import csv
import re
from pathlib import Path

from cropline.demo import main
from cropline.eval.offset_eval import evaluate_offset


def test_demo_runs_and_reports_both_runs(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["--out", str(out), "--duration-s", "1.5", "--speed-kmh", "5"]) == 0
    text = capsys.readouterr().out
    truth = out / "drive" / "ground_truth.csv"
    plain = evaluate_offset(out / "run" / "offsets.csv", truth)
    mapped = evaluate_offset(out / "run_ground_map" / "offsets.csv", truth)
    alone = evaluate_offset(out / "run_no_map" / "offsets.csv", truth)
    assert f"RMSE {plain.offset_mm.rmse:.2f}" in text
    shown = re.search(r"the ground map\): offset RMSE ([0-9.]+) mm", text)
    assert shown and float(shown.group(1)) == round(mapped.offset_mm.rmse, 1)
    shown = re.search(r"\(--no-ground-map\): offset RMSE ([0-9.]+) mm", text)
    assert shown and float(shown.group(1)) == round(alone.offset_mm.rmse, 1)
    assert plain.frames_joined == mapped.frames_joined == alone.frames_joined == 45
    assert mapped.lost_row_frames == 0

    def map_points(folder: str) -> list[int]:
        return [int(r["map_points"]) for r in csv.DictReader(open(out / folder / "offsets.csv"))]

    assert max(map_points("run")) > 0 and max(map_points("run_ground_map")) > 0 and max(map_points("run_no_map")) == 0
    assert (out / "run" / "annotated.mp4").is_file() and not (out / "run_ground_map" / "annotated.mp4").exists()

"""``cropline eval offset``: errors of a run against ground truth, on CSVs with known errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.eval.offset_eval import evaluate_offset

RUN_HEADER = "frame,time_s,offset_mm,heading_deg,plants,rows,confidence,state,status,paper_offset_mm,t_detect_ms"
TRUTH_HEADER = "frame,time_s,distance_mm,lateral_mm,heading_deg,offset_mm,camera_offset_mm,n_plants_visible"


def write_pair(tmp_path, n=40, *, offset_error=None, heading_error=None, states=None, drop_run=(), paper_error=0.0):
    """A ground truth (sinusoid offset, heading) and a run that differs from it by the given errors."""
    frames = np.arange(n)
    true_off = 50 * np.sin(frames / 7)
    true_head = 2 * np.cos(frames / 9)
    offset_error = np.zeros(n) if offset_error is None else offset_error
    heading_error = np.zeros(n) if heading_error is None else heading_error
    states = ["tracking"] * n if states is None else states
    truth = [TRUTH_HEADER] + [f"{f},{f / 30:.4f},{f * 20.0},0,{true_head[f]:.6f},{true_off[f]:.6f},{true_off[f]:.6f},9"
                              for f in frames]
    run = [RUN_HEADER]
    for f in frames:
        if f in drop_run:
            continue
        off = "" if states[f] not in ("tracking", "coasting") else f"{true_off[f] + offset_error[f]:.6f}"
        head = "" if not off else f"{true_head[f] + heading_error[f]:.6f}"
        run.append(f"{f},{f / 30:.4f},{off},{head},12,3,0.9,{states[f]},ok,{true_off[f] + paper_error:.6f},4.2")
    (tmp_path / "gt.csv").write_text("\n".join(truth) + "\n")
    (tmp_path / "run.csv").write_text("\n".join(run) + "\n")
    return tmp_path / "run.csv", tmp_path / "gt.csv"


def test_known_errors_give_known_statistics(tmp_path):
    n = 40
    off_err = np.zeros(n)
    off_err[:20] = 3.0
    off_err[20:] = -4.0  # RMSE sqrt((20·9 + 20·16)/40) = sqrt(12.5); max 4; mean −0.5
    head_err = np.full(n, 0.25)
    head_err[5] = -1.0
    run, gt = write_pair(tmp_path, n, offset_error=off_err, heading_error=head_err)
    ev = evaluate_offset(run, gt)
    assert ev.frames_joined == ev.frames_with_offset == n
    assert ev.offset_mm.rmse == pytest.approx(math.sqrt(12.5), abs=1e-5)
    assert ev.offset_mm.max_abs == pytest.approx(4.0, abs=1e-5)
    assert ev.offset_mm.mean == pytest.approx(-0.5, abs=1e-5)
    assert ev.offset_mm.p95_abs == pytest.approx(4.0, abs=1e-5)
    assert ev.heading_deg.max_abs == pytest.approx(1.0, abs=1e-5)
    assert ev.heading_deg.rmse == pytest.approx(math.sqrt((39 * 0.0625 + 1) / 40), abs=1e-5)
    assert ev.lost_row_frames == 0


def test_lost_frames_are_counted_and_left_out_of_the_errors(tmp_path):
    n = 30
    states = ["tracking"] * n
    for f in (3, 4, 5):
        states[f] = "lost"
    states[10] = "no_plants"
    states[11] = "coasting"  # coasting still reports an offset, but is not tracking
    off_err = np.zeros(n)
    off_err[11] = 10.0
    run, gt = write_pair(tmp_path, n, offset_error=off_err, states=states, drop_run=(29,))
    ev = evaluate_offset(run, gt)
    assert ev.frames_run == 29 and ev.frames_truth == 30 and ev.frames_joined == 29
    assert ev.frames_with_offset == 29 - 4
    assert ev.lost_row_frames == 5
    assert ev.states["lost"] == 3 and ev.states["no_plants"] == 1 and ev.states["coasting"] == 1
    assert ev.offset_mm.max_abs == pytest.approx(10.0, abs=1e-5)
    assert ev.offset_mm.n == 25


def test_another_run_column_can_be_scored(tmp_path):
    run, gt = write_pair(tmp_path, 20, paper_error=7.0)
    ev = evaluate_offset(run, gt, offset_column="paper_offset_mm")
    assert ev.offset_mm.rmse == pytest.approx(7.0, abs=1e-5)
    assert ev.offset_column == "paper_offset_mm"


def test_heading_errors_wrap_around(tmp_path):
    run, gt = write_pair(tmp_path, 10, heading_error=np.full(10, 359.0))
    assert evaluate_offset(run, gt).heading_deg.max_abs == pytest.approx(1.0, abs=1e-5)


def test_bad_files_give_one_clear_error(tmp_path):
    run, gt = write_pair(tmp_path, 10)
    lines = run.read_text().splitlines()
    (tmp_path / "nocol.csv").write_text(lines[0].replace("state", "status2") + "\n" + "\n".join(lines[1:]))
    with pytest.raises(InputError, match=r"nocol\.csv:1: state: no column 'state'"):
        evaluate_offset(tmp_path / "nocol.csv", gt)
    (tmp_path / "dup.csv").write_text("\n".join(lines + [lines[1]]) + "\n")
    with pytest.raises(InputError, match=r"dup\.csv:12: frame: frame 0 appears twice"):
        evaluate_offset(tmp_path / "dup.csv", gt)
    bad = lines[:3] + [lines[3].replace(lines[3].split(",")[2], "abc", 1)] + lines[4:]
    (tmp_path / "badnum.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(InputError, match=r"badnum\.csv:4: offset_mm: 'abc' is not a number"):
        evaluate_offset(tmp_path / "badnum.csv", gt)
    other = tmp_path / "other"
    other.mkdir()
    _, gt_other = write_pair(other, 5)
    shifted = [RUN_HEADER] + [f"{100 + i},0,1,0,1,1,1,tracking,ok,0,1" for i in range(5)]
    (tmp_path / "far.csv").write_text("\n".join(shifted) + "\n")
    with pytest.raises(InputError, match="no frame number in common"):
        evaluate_offset(tmp_path / "far.csv", gt_other)


def test_cli_prints_text_and_json_and_writes_json(tmp_path):
    off_err = np.full(25, 2.0)
    run, gt = write_pair(tmp_path, 25, offset_error=off_err)
    runner = CliRunner()
    res = runner.invoke(cli, ["eval", "offset", str(run), str(gt)])
    assert res.exit_code == 0, res.output
    assert "RMSE 2.00" in res.output and "lost-row frames (state != tracking): 0 of 25" in res.output
    out = tmp_path / "ev.json"
    res = runner.invoke(cli, ["eval", "offset", str(run), str(gt), "--json", "--out", str(out)])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["offset_mm"]["rmse"] == pytest.approx(2.0, abs=1e-5)
    assert json.loads(out.read_text()) == data
    res = runner.invoke(cli, ["eval", "offset", str(run), str(gt), "--out", str(out)])
    assert res.exit_code == 2 and "already exists" in res.output
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,offset_mm\n1,2\n")
    res = runner.invoke(cli, ["eval", "offset", str(bad), str(gt)])
    assert res.exit_code == 2
    assert "no column 'state'" in res.output and "Traceback" not in res.output


def test_cli_error_plot(tmp_path):
    import cv2

    run, gt = write_pair(tmp_path, 25, offset_error=np.linspace(-3, 3, 25))
    png = tmp_path / "errors.png"
    res = CliRunner().invoke(cli, ["eval", "offset", str(run), str(gt), "--plot", str(png)])
    assert res.exit_code == 0, res.output
    image = cv2.imread(str(png))
    assert image is not None and image.shape[1] > 800

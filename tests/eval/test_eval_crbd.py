"""``cropline eval crbd`` on a small CRBD folder: a synthetic one with known answers, and a slice of the real one."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.eval.crbd import list_crbd, run_crbd
from cropline.eval.crda import crda, read_crp, read_tmg

CRBD = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "crbd"
needs_crbd = pytest.mark.skipif(not (CRBD / "gt").is_dir(), reason=f"real CRBD data not found at {CRBD}")


def synthetic_crbd(root: Path, n: int = 3) -> Path:
    """A CRBD-shaped folder: green perspective rows on brown soil, exact .crp ground truth, and a "tmgem" result
    that is the ground truth shifted by 0.05·d (so it scores exactly 0.75)."""
    (root / "images").mkdir(parents=True)
    (root / "gt").mkdir()
    (root / "tmgem").mkdir()
    lines = []
    for i in range(n):
        name = f"crop_row_{i + 1:03d}"
        v = np.arange(40, 240) + 0.5
        d = 0.4 * (v + 30)
        c = -10.0 + 8 * i + 0.1 * (v - 240)
        img = np.empty((240, 320, 3), np.uint8)
        img[:] = (70, 95, 120)
        for k in range(-8, 9):
            u = c + k * d + 160
            for vv, uu, dd in zip(v.astype(int), u, d, strict=True):
                lo, hi = int(round(uu - 0.08 * dd)), int(round(uu + 0.08 * dd))
                img[vv, max(lo, 0):max(min(hi, 320), 0)] = (50, 150, 70)
        cv2.imwrite(str(root / "images" / f"{name}.JPG"), img)
        (root / "gt" / f"{name}.crp").write_text("".join(f"{a:.6f}\t{b:.6f}\n" for a, b in zip(c, d, strict=True)))
        u_tm = np.zeros((240, 3))
        u_tm[40:] = np.column_stack([c + k * d + 160 + 0.05 * d for k in (-1, 0, 1)])
        (root / "tmgem" / f"{name}.tmg").write_text("".join("\t".join(f"{x:.6f}" for x in r) + "\n" for r in u_tm))
        lines.append(f"{name}.JPG\t{'straight' if i == 0 else 'curved'}")
    (root / "classification.txt").write_text("\n".join(lines) + "\n")
    return root


def test_synthetic_folder_scores_ours_and_tmgem_side_by_side(tmp_path):
    root = synthetic_crbd(tmp_path / "crbd")
    report = run_crbd(root, "ours", out_dir=tmp_path / "out", annotate=2, progress=False)
    assert report.count() == 3 and report.count("straight") == 1
    assert report.mean(tmgem=True) == pytest.approx(0.75, abs=1e-4)
    assert report.mean() > 0.9  # clean rows on bare soil
    rows = list(csv.DictReader(open(tmp_path / "out" / "crda.csv")))
    assert [r["name"] for r in rows] == ["crop_row_001", "crop_row_002", "crop_row_003"]
    assert all(float(r["crda"]) > 0.9 and float(r["confidence"]) > 0.5 for r in rows)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["crda_all"] == pytest.approx(report.mean())
    assert summary["tmgem_crda_straight"] == pytest.approx(0.75, abs=1e-4)
    assert len(list((tmp_path / "out" / "annotated").glob("*.png"))) == 2
    assert read_tmg(tmp_path / "out" / "tmg" / "crop_row_002.tmg").shape == (240, 3)


def test_cli_tmgem_method_and_errors(tmp_path):
    root = synthetic_crbd(tmp_path / "crbd", n=2)
    runner = CliRunner()
    res = runner.invoke(cli, ["eval", "crbd", str(root), "--method", "tmgem", "--quiet"])
    assert res.exit_code == 0, res.output
    assert "CRDA (tmgem): straight 0.7500 (1 images)  curved 0.7500 (1)  all 0.7500 (2)" in res.output
    out = tmp_path / "out"
    res = runner.invoke(cli, ["eval", "crbd", str(root), "--quiet", "--out", str(out), "--annotate", "0"])
    assert res.exit_code == 0, res.output
    assert "CRDA (ours)" in res.output and "CRDA (tmgem)" in res.output
    res = runner.invoke(cli, ["eval", "crbd", str(root), "--quiet", "--out", str(out)])
    assert res.exit_code == 2 and "already exists" in res.output
    (root / "gt" / "crop_row_002.crp").unlink()
    res = runner.invoke(cli, ["eval", "crbd", str(root), "--quiet"])
    assert res.exit_code == 2 and "crop_row_002.crp: listed in classification.txt but missing" in res.output
    (root / "classification.txt").unlink()
    res = runner.invoke(cli, ["eval", "crbd", str(root), "--quiet"])
    assert res.exit_code == 2 and "no classification.txt" in res.output
    assert "Traceback" not in res.output


@needs_crbd
def test_real_crbd_slice_beats_tmgem(tmp_path):
    """Every 12th real image (12 of 141, mixed straight and curved), linked into a temporary CRBD folder."""
    items = list_crbd(CRBD)[::12]
    root = tmp_path / "crbd"
    for sub in ("images", "gt", "tmgem"):
        (root / sub).mkdir(parents=True)
    for it in items:
        os.symlink(it.image_path.resolve(), root / "images" / it.image_path.name)
        os.symlink(it.gt_path.resolve(), root / "gt" / it.gt_path.name)
        os.symlink(it.tmg_path.resolve(), root / "tmgem" / it.tmg_path.name)
    (root / "classification.txt").write_text("".join(f"{it.image_path.name}\t{it.kind}\n" for it in items))
    report = run_crbd(root, "ours", out_dir=tmp_path / "out", annotate=0, progress=False)
    assert report.count() == 12
    # a value in every scored image row, so the official CRDA.m (which zeroes an image for one NaN) agrees
    for it in items:
        u = read_tmg(tmp_path / "out" / "tmg" / f"{it.name}.tmg")
        gt = read_crp(it.gt_path)
        assert np.isfinite(u[gt.first_row_v:]).all(), it.name
        assert crda(u, gt, missing="matlab").value == pytest.approx(crda(u, gt).value)
    # measured on this slice: ours 0.778, TMGEM 0.735 (over all 141: ours 0.79, TMGEM 0.756)
    assert report.mean() > report.mean(tmgem=True)
    assert report.mean() > 0.74

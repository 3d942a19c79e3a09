"""``cropline simulate`` through click's CliRunner."""

from __future__ import annotations

import csv

from click.testing import CliRunner

from cropline.cli import cli


def _invoke(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_simulate_help_has_examples() -> None:
    for cmd in (["simulate", "run", "--help"], ["simulate", "step", "--help"], ["gnss", "xte", "--help"]):
        r = _invoke(*cmd)
        assert r.exit_code == 0 and "Example" in r.output


def test_simulate_run_prints_the_paper_next_to_ours_and_writes_outputs(tmp_path) -> None:
    out = tmp_path / "sim"
    r = _invoke("simulate", "run", "--speeds", "2.25", "--runs", "1", "--run-length-m", "6", "--out", str(out),
                "--fault", "stop@3-4")
    assert r.exit_code == 0, r.output
    row = [line for line in r.output.splitlines() if line.startswith("paper ") and "2.25" in line][0]
    assert "87.4" in row and "0.5" in row  # Table 2 and Table 3 at 2.25 km/h
    assert "stop 3-4 s: PASS" in r.output
    with (out / "summary.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(x["loop"], float(x["speed_kmh"])) for x in rows] == [("paper", 2.25), ("best", 2.25)]
    assert rows[0]["paper_accuracy_pct"] == "87.4"
    assert sorted(p.suffix for p in out.iterdir()).count(".png") == 2
    assert "no offset for" in (out / "events.log").read_text()
    again = _invoke("simulate", "run", "--speeds", "2.25", "--runs", "1", "--run-length-m", "6", "--out", str(out))
    assert again.exit_code == 2 and "--force" in again.output


def test_simulate_run_bad_input_is_one_line_exit_2(tmp_path) -> None:
    r = _invoke("simulate", "run", "--speeds", "fast")
    assert r.exit_code == 2 and "--speeds" in r.output and "Traceback" not in r.output
    r = _invoke("simulate", "run", "--speeds", "2", "--fault", "melt@3")
    assert r.exit_code == 2 and "unknown fault" in r.output
    r = _invoke("simulate", "run", "--offsets", str(tmp_path / "none.csv"))
    assert r.exit_code == 2 and "no such offsets CSV" in r.output


def test_simulate_step_table() -> None:
    r = _invoke("simulate", "step", "--controller", "nnpid", "--speeds-mps", "none,0.7", "--targets", "-30,20",
                "--duration-s", "8")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert any(line.startswith("nnpid") and "no rule" in line for line in lines)
    assert any(line.startswith("paper") and "0.932" in line for line in lines)

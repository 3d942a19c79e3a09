"""``cropline simulate`` and ``cropline gnss`` through click's CliRunner."""

from __future__ import annotations

import csv
import time

from click.testing import CliRunner

from cropline.cli import cli
from cropline.control.transport import UdpTransport
from cropline.gnss.nmea import ABLine, nmea_sentence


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


def _log(tmp_path, line: ABLine):
    def dm(v, digits):
        minutes = round(abs(v) * 60, 7)  # round first, so that 44°59.99999999' becomes 45°00.0000000'
        d = int(minutes // 60)
        return f"{d:0{digits}d}{minutes - 60 * d:010.7f}"

    rows = []
    for k in range(20):
        lat, lon = line.point_at(0.1 * k, 25.0)
        rows.append(nmea_sentence(f"GPGGA,1200{k:02d}.00,{dm(lat, 2)},N,{dm(lon, 3)},E,4,18,0.7,100,M,40,M,,"))
        rows.append(nmea_sentence("GPVTG,0.0,T,,M,0.194,N,0.36,K,A"))
    rows.insert(5, "$GPGGA,garbage*00")
    path = tmp_path / "drive.nmea"
    path.write_text("\n".join(rows) + "\n")
    return path


def test_gnss_xte_summary_csv_and_send(tmp_path) -> None:
    line = ABLine.from_points((45.0, 7.0), (45.001, 7.0))
    log = _log(tmp_path, line)
    rx = UdpTransport.listen("127.0.0.1", 0)
    host, port = rx.local_address
    out = tmp_path / "xte.csv"
    try:
        r = _invoke("gnss", "xte", str(log), "--a", "45.0,7.0", "--b", "45.001,7.0", "--out", str(out),
                    "--send", f"udp:{host}:{port}")
        assert r.exit_code == 0, r.output
        assert "20 fixes" in r.output and "1 bad" in r.output and "mean 25.0 mm" in r.output
        with out.open() as fh:
            rows = list(csv.DictReader(fh))
        assert len(rows) == 20 and abs(float(rows[3]["xte_mm"]) - 25.0) < 1.0
        assert abs(float(rows[3]["speed_mps"]) - 0.194 * 1852 / 3600) < 1e-3
        got = []
        deadline = time.monotonic() + 2.0
        while len(got) < 20 and time.monotonic() < deadline:
            got += rx.receive(timeout_s=0.1)
        assert len(got) == 20 and all(abs(m.offset_mm - 25.0) < 1.0 for m in got)
        assert all(m.flags & 0x40 for m in got)  # SOURCE_GNSS
    finally:
        rx.close()


def test_gnss_xte_errors(tmp_path) -> None:
    r = _invoke("gnss", "xte", str(tmp_path / "none.nmea"), "--a", "45,7", "--b", "45.001,7")
    assert r.exit_code == 2 and "no such NMEA log" in r.output
    log = _log(tmp_path, ABLine.from_points((45.0, 7.0), (45.001, 7.0)))
    r = _invoke("gnss", "xte", str(log), "--a", "45;7", "--b", "45.001,7")
    assert r.exit_code == 2 and "--a" in r.output
    r = _invoke("gnss", "xte", str(log), "--a", "45,7", "--b", "45.001,7", "--strict")
    assert r.exit_code == 2 and "drive.nmea:6" in r.output and "checksum" in r.output

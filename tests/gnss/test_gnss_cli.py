"""``cropline gnss`` through click's CliRunner."""

from __future__ import annotations

import csv
import time

from click.testing import CliRunner

from cropline.cli import cli
from cropline.control.transport import UdpTransport
from cropline.gnss.nmea import ABLine, nmea_sentence


def _invoke(*args: str):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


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
        assert (tmp_path / "xte.png").stat().st_size > 0 and "wrote" in r.output  # the plot beside the CSV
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

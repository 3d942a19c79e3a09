"""Hostile NMEA input: noise bytes are skipped and counted, impossible values refuse their sentence, a binary
file is one clear error."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from cropline.cli import cli
from cropline.errors import InputError
from cropline.gnss import nmea as gnss
from cropline.gnss.nmea import (
    NmeaError,
    NmeaNonAsciiError,
    NmeaRangeError,
    NmeaStats,
    nmea_sentence,
    open_nmea,
    parse_sentence,
    read_fixes,
)

GOOD = "GNGGA,100000.00,4500.0000000,N,00700.0000000,E,4,18,0.7,100.0,M,40.0,M,,"


def _gga(t: int) -> str:
    return nmea_sentence(GOOD.replace("100000.00", f"10{t // 60:02d}{t % 60:02d}.00"))


@pytest.mark.parametrize("body, kind, words", [
    (GOOD.replace("4500.0000000", "9500.0000000"), NmeaRangeError, "latitude 95.000000° is beyond 90°"),
    (GOOD.replace("00700.0000000", "18100.0000000"), NmeaRangeError, "longitude 181.000000° is beyond 180°"),
    (GOOD.replace(",N,", ",,"), NmeaError, "latitude '4500.0000000' has an empty hemisphere field"),
    (GOOD.replace(",E,", ",,"), NmeaError, "longitude '00700.0000000' has an empty hemisphere field"),
    (GOOD.replace(",N,", ",E,"), NmeaError, "hemisphere 'E' is not N/S"),
    (GOOD.replace("0.7,100.0", "0.7,1e308"), NmeaRangeError, "altitude \\(m\\) '1e308' is out of range"),
    (GOOD.replace("0.7,100.0", "nan,100.0"), NmeaRangeError, "HDOP 'nan' is out of range"),
    ("GPRMC,100000.00,A,4500.000,N,00700.000,E,-3.0,10.0,010126,,,A", NmeaRangeError, "speed \\(knots\\) '-3.0'"),
    ("GPRMC,100000.00,A,4500.000,N,00700.000,E,5000,10.0,010126,,,A", NmeaRangeError, "speed \\(knots\\) '5000'"),
    ("GPRMC,100000.00,A,4500.000,N,00700.000,E,1e308,10.0,010126,,,A", NmeaRangeError, "speed \\(knots\\) '1e308'"),
    ("GNVTG,054.7,T,034.4,M,inf,N,010.2,K,A", NmeaRangeError, "speed \\(knots\\) 'inf'"),
    ("GPRMC,256000.00,A,4500.000,N,00700.000,E,1.0,10.0,010126,,,A", NmeaRangeError, "not a time of day"),
])
def test_out_of_range_sentences_are_refused(body: str, kind: type, words: str) -> None:
    with pytest.raises(kind, match=words):
        parse_sentence(nmea_sentence(body))


def test_non_ascii_line_is_skipped_and_counted() -> None:
    noisy = "$GNGGA,100001.00,45\u00ff00.000,N,00700.000,E,4,18,0.7,100.0,M,40.0,M,,*00"
    with pytest.raises(NmeaNonAsciiError):
        parse_sentence(noisy)
    stats = NmeaStats()
    fixes = list(read_fixes([_gga(0), noisy, "\ufffd\ufffd\n", _gga(2),
                             nmea_sentence(GOOD.replace("4500.0000000", "9500.0000000"))], stats=stats))
    assert len(fixes) == 2 and stats.bad == 3 and stats.non_ascii == 2 and stats.invalid == 1
    with pytest.raises(InputError, match=r"drive\.nmea:2: non-ASCII"):
        list(read_fixes([_gga(0), noisy], strict=True, source="drive.nmea"))


def test_non_ascii_bytes_in_a_file_do_not_kill_the_reader(tmp_path: Path) -> None:
    path = tmp_path / "drive.nmea"
    path.write_bytes(b"\n".join([_gga(0).encode(), b"$GNGGA,\xff\xfe\x80garbage*12", _gga(1).encode(),
                                 b"\xc3\xa9\xc3\xa9", _gga(2).encode()]) + b"\n")
    stats = NmeaStats()
    fixes = list(read_fixes(open_nmea(path), stats=stats))
    assert len(fixes) == 3 and stats.non_ascii == 2
    result = CliRunner().invoke(cli, ["gnss", "xte", str(path), "--a", "45.0,7.0", "--b", "45.001,7.0"])
    assert result.exit_code == 0, result.output
    assert "3 fixes" in result.output and "2 bad" in result.output


def test_non_ascii_bytes_on_a_serial_port_do_not_kill_the_reader(monkeypatch: pytest.MonkeyPatch) -> None:
    serial = pytest.importorskip("serial")
    lines = [_gga(0).encode() + b"\r\n", b"\x00\xff\xfe$GP\x93\r\n", _gga(1).encode() + b"\r\n"]

    class Port:
        def readline(self):
            if not lines:
                raise serial.SerialException("closed")
            return lines.pop(0)

        def close(self):
            pass

    monkeypatch.setattr(serial, "serial_for_url", lambda *a, **k: Port())
    stats = NmeaStats()
    fixes = list(read_fixes(open_nmea("serial:/dev/ttyFAKE@9600"), stats=stats))
    assert len(fixes) == 2 and stats.non_ascii == 1 and stats.bad == 1


def test_binary_file_is_not_nmea(tmp_path: Path) -> None:
    path = tmp_path / "photo.nmea"
    path.write_bytes(bytes(range(256)) * 64)
    with pytest.raises(InputError, match=r"photo\.nmea: not an NMEA text file: no valid NMEA sentence in its first "
                                         r"16 KB \(binary content\)"):
        open_nmea(path)
    result = CliRunner().invoke(cli, ["gnss", "xte", str(path), "--a", "45.0,7.0", "--b", "45.001,7.0"])
    assert result.exit_code == 2 and isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output and f"{path}: not an NMEA text file" in result.output


def test_csv_and_empty_files_are_not_nmea(tmp_path: Path) -> None:
    csv = tmp_path / "offsets.csv"
    csv.write_text("frame,offset_mm\n" + "".join(f"{i},{i * 0.5}\n" for i in range(100)))
    with pytest.raises(InputError, match=r"offsets\.csv: not an NMEA text file"):
        open_nmea(csv)
    empty = tmp_path / "empty.nmea"
    empty.write_text("")
    with pytest.raises(InputError, match=r"empty\.nmea: is empty"):
        open_nmea(empty)


def test_first_valid_sentence_after_noise_is_enough(tmp_path: Path) -> None:
    path = tmp_path / "drive.nmea"
    path.write_bytes(b"\xff" * 100 + b"\n" + _gga(0).encode() + b"\n")
    assert len(list(read_fixes(open_nmea(path)))) == 1
    assert gnss.MAX_SPEED_KNOTS == 1000 and math.isfinite(gnss.KNOT_MPS)

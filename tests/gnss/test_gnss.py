"""GNSS: NMEA parsing with checksums, A-B line cross-track error, speed, and vision + GNSS fusion."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cropline.control.protocol import OffsetFlags
from cropline.errors import InputError
from cropline.gnss.fusion import FusionConfig, OffsetFusion
from cropline.gnss.nmea import (
    ABLine,
    Gga,
    NmeaError,
    NmeaStats,
    Rmc,
    Vtg,
    cross_track_series,
    nmea_checksum,
    nmea_sentence,
    parse_sentence,
    read_fixes,
)

# the widely quoted example sentences (their checksums are part of the example)
GGA = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
RMC = "$GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W*6A"


def test_checksum_and_known_sentences() -> None:
    assert nmea_checksum("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,") == 0x47
    gga = parse_sentence(GGA)
    assert isinstance(gga, Gga)
    assert gga.time_s == 12 * 3600 + 35 * 60 + 19
    assert gga.lat_deg == pytest.approx(48 + 7.038 / 60) and gga.lon_deg == pytest.approx(11 + 31.0 / 60)
    assert (gga.quality, gga.satellites, gga.hdop, gga.altitude_m) == (1, 8, 0.9, 545.4)
    rmc = parse_sentence(RMC)
    assert isinstance(rmc, Rmc) and rmc.valid
    assert rmc.speed_mps == pytest.approx(22.4 * 1852 / 3600) and rmc.course_deg == 84.4
    vtg = parse_sentence(nmea_sentence("GNVTG,054.7,T,034.4,M,005.5,N,010.2,K,A"))
    assert isinstance(vtg, Vtg) and vtg.speed_mps == pytest.approx(5.5 * 1852 / 3600)
    south_west = parse_sentence(nmea_sentence("GNGGA,000000.00,3330.000,S,07030.000,W,4,20,0.6,10.0,M,0,M,,"))
    assert south_west.lat_deg == pytest.approx(-33.5) and south_west.lon_deg == pytest.approx(-70.5)
    assert parse_sentence(nmea_sentence("GPGSV,3,1,11,03,03,111,00")) is None


@pytest.mark.parametrize("line, words", [
    (GGA[:-2] + "48", "checksum mismatch"),
    (GGA.split("*")[0], "no '\\*hh' checksum"),
    ("GPGGA,1,2*00", "no '\\$'"),
    (nmea_sentence("GPGGA,123519,48x7.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"), "coordinate"),
])
def test_bad_sentences_raise(line: str, words: str) -> None:
    with pytest.raises(NmeaError, match=words):
        parse_sentence(line)


def _dm(value: float, digits: int) -> str:
    minutes = round(abs(value) * 60, 7)  # round first, so that 44°59.99999999' becomes 45°00.0000000'
    d = int(minutes // 60)
    return f"{d:0{digits}d}{minutes - 60 * d:010.7f}"


def _gga(t: float, lat: float, lon: float, quality: int = 4) -> str:
    hh, mm, ss = int(t // 3600), int(t % 3600 // 60), t % 60
    return nmea_sentence(f"GNGGA,{hh:02d}{mm:02d}{ss:05.2f},{_dm(lat, 2)},{'N' if lat >= 0 else 'S'},"
                         f"{_dm(lon, 3)},{'E' if lon >= 0 else 'W'},{quality},18,0.7,100.0,M,40.0,M,,")


def test_ab_line_cross_track_sign_and_accuracy() -> None:
    line = ABLine.from_points((45.0, 7.0), (45.001, 7.0007))
    assert 100 < line.length_m < 150
    for along, right in [(0.0, 0.0), (10.0, 37.5), (60.0, -120.0), (200.0, 3.0)]:
        lat, lon = line.point_at(along, right)
        assert line.cross_track_mm(lat, lon) == pytest.approx(right, abs=0.5)
        assert line.along_track_m(lat, lon) == pytest.approx(along, abs=1e-3)
    # a due-north line: a point to the east is to the RIGHT (positive), as the project's offset sign wants
    north = ABLine.from_points((45.0, 7.0), (45.001, 7.0))
    assert min(north.bearing_deg, 360.0 - north.bearing_deg) == pytest.approx(0.0, abs=1e-6)
    assert north.cross_track_mm(45.0005, 7.00001) > 0 > north.cross_track_mm(45.0005, 6.99999)
    shifted = ABLine.from_points((45.0, 7.0), (45.001, 7.0), line_offset_mm=150.0)
    lat, lon = north.point_at(50.0, 150.0)
    assert shifted.cross_track_mm(lat, lon) == pytest.approx(0.0, abs=0.5)


def test_ab_line_errors() -> None:
    with pytest.raises(InputError, match="at least 1 m"):
        ABLine.from_points((45.0, 7.0), (45.0, 7.000001))
    with pytest.raises(InputError, match="latitude"):
        ABLine.from_points((95.0, 7.0), (45.0, 7.0))


def test_log_to_cross_track_series_with_speed_and_torn_lines(tmp_path) -> None:
    line = ABLine.from_points((45.0, 7.0), (45.001, 7.0))
    truth = []
    lines = []
    for k in range(50):
        t = 36000.0 + 0.1 * k
        right = 40.0 * math.sin(k / 8)
        lat, lon = line.point_at(0.125 * k, right)  # 1.25 m/s
        truth.append(right)
        lines.append(_gga(t, lat, lon))
        if k == 20:
            lines.append(lines[-1][:30])  # a torn line: skipped, counted
    lines.append(_gga(36005.0, 45.0, 7.0, quality=0))  # no fix: not a position
    stats = NmeaStats()
    series = cross_track_series(read_fixes(lines, stats=stats), line)
    assert stats.fixes == 50 and stats.bad == 1 and stats.no_fix == 1
    assert np.allclose(series.xte_mm, truth, atol=1.0)  # NMEA's 1e-7 minute rounding is ~0.2 mm
    assert np.nanmedian(series.speed_mps) == pytest.approx(1.25, abs=0.01)  # from positions: no RMC/VTG here
    path = tmp_path / "drive.nmea"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"drive.nmea:22"):
        list(read_fixes(path.read_text().splitlines(), strict=True, source=path))


def test_rmc_speed_and_course_give_heading_error() -> None:
    line = ABLine.from_points((45.0, 7.0), (45.001, 7.0))
    lat, lon = line.point_at(5.0, 10.0)
    rmc = nmea_sentence(f"GPRMC,100000.00,A,{_dm(lat, 2)},N,{_dm(lon, 3)},E,1.944,2.5,010126,,,A")
    series = cross_track_series(read_fixes([_gga(36000.0, lat, lon), rmc]), line)
    assert series.speed_mps[0] == pytest.approx(1.0, abs=1e-3) and series.heading_error_deg[0] == pytest.approx(2.5)


def test_fusion_learns_the_row_to_line_bias_and_carries_on_when_the_row_is_lost() -> None:
    rng = np.random.default_rng(0)
    fusion = OffsetFusion(FusionConfig(vision_sigma_mm=3.0, gnss_sigma_mm=12.0))
    bias = 80.0  # the sown row lies 80 mm right of the A-B line
    t = 0.0
    for k in range(300):  # 30 s with both sources
        t = 0.1 * k
        offset = 20.0 * math.sin(t / 4)
        fusion.update_vision(t, offset + rng.normal(0, 3.0))
        fusion.update_gnss(t, offset + bias + rng.normal(0, 12.0))
    assert fusion.estimate(t).bias_mm == pytest.approx(bias, abs=6.0)
    assert fusion.estimate(t).flags == OffsetFlags.SOURCE_FUSED
    errors = []
    for k in range(300, 400):  # 10 s of lost row: GNSS alone, through the learned bias
        t = 0.1 * k
        offset = 20.0 * math.sin(t / 4)
        fusion.update_gnss(t, offset + bias + rng.normal(0, 12.0))
        errors.append(fusion.estimate(t).offset_mm - offset)
    assert abs(np.mean(errors)) < 8.0 and np.sqrt(np.mean(np.square(errors))) < 12.0
    est = fusion.estimate(t)
    assert est.flags == OffsetFlags.SOURCE_GNSS and est.vision_age_s > 9.0
    # a plain GNSS reading would be 80 mm off
    assert abs(np.mean(errors)) < abs(bias) / 5


def test_fusion_gates_a_wild_vision_offset() -> None:
    fusion = OffsetFusion()
    for k in range(50):
        fusion.update_vision(0.1 * k, 10.0)
        fusion.update_gnss(0.1 * k, 10.0)
    assert not fusion.update_vision(5.0, 500.0)
    assert fusion.estimate(5.0).offset_mm == pytest.approx(10.0, abs=1.0)

"""GNSS deviation source: NMEA GGA / RMC / VTG, an A-B line, cross-track error in mm and speed.

The second paper steers its hitch from the deviation between a GNSS position and a planned path; with an RTK
receiver (the paper's R60: ±2.5 cm) that is an offset source of its own, or a partner for the vision offset
(:mod:`cropline.gnss.fusion`) when the camera loses the row.

- :func:`parse_sentence` checks the ``*hh`` checksum (XOR of the bytes between ``$`` and ``*``) and parses GGA
  (position, fix quality, satellites, HDOP), RMC (position, validity, speed, course) and VTG (course, speed) from
  any talker (GP, GN, GL, ...); other sentences are ignored. A line with non-ASCII bytes (line noise on a serial
  port, a binary file) is refused, as is a sentence with a value out of range (latitude beyond 90°, longitude
  beyond 180°, negative or absurd speed, ``nan``/``inf``/``1e308``) or a coordinate without its hemisphere:
  :func:`read_fixes` counts and skips them.
- :func:`read_fixes` merges the sentences of one epoch into :class:`GnssFix` records; :func:`open_nmea` reads a
  log file or a serial port (``serial:/dev/ttyUSB1@9600``).
- :class:`ABLine` puts a local tangent plane (WGS-84, east-north-up at A) under the field; its
  :meth:`~ABLine.cross_track_mm` is the signed lateral distance from the line A→B, **positive = right** of the
  direction of travel A→B, which is the project's offset sign (positive offset = implement right of the row).

Example::

    line = ABLine.from_points((45.00000, 7.00000), (45.00100, 7.00000))   # 111 m due north
    series = cross_track_series(read_fixes(open_nmea("drive.nmea")), line)
    series.xte_mm, series.speed_mps
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cropline.errors import InputError

KNOT_MPS = 1852.0 / 3600.0
KMH_MPS = 1.0 / 3.6
# WGS-84
_A = 6_378_137.0
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)


class NmeaError(ValueError):
    """A sentence that cannot be used: bad checksum, malformed field."""


class NmeaNonAsciiError(NmeaError):
    """A line with bytes outside ASCII: line noise or binary data, not NMEA 0183."""


class NmeaRangeError(NmeaError):
    """A well-formed sentence with a value no receiver reports (latitude 95°, speed -3 kn, 1e308)."""


#: Speeds above this many knots (about 1850 km/h) are no field vehicle's: the sentence is refused.
MAX_SPEED_KNOTS = 1000.0
#: Bytes at the start of an NMEA file that must hold at least one valid sentence.
NMEA_SNIFF_BYTES = 64 * 1024
#: Longer lines are cut here when reading (NMEA 0183 allows 82 characters).
MAX_LINE_BYTES = 1024


def nmea_checksum(body: str) -> int:
    """XOR of the characters between ``$`` and ``*``."""
    c = 0
    for ch in body.encode("ascii"):
        c ^= ch
    return c


def nmea_sentence(body: str) -> str:
    """``$BODY*hh`` with the checksum filled in (for tests, simulators and replay)."""
    return f"${body}*{nmea_checksum(body):02X}"


@dataclass(frozen=True)
class Gga:
    """GGA: time of day (s, UTC), latitude/longitude (deg, north/east positive), fix quality (0 invalid, 1 GPS,
    2 DGPS, 4 RTK fixed, 5 RTK float), satellites, HDOP, altitude above the geoid (m)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    quality: int
    satellites: int
    hdop: float
    altitude_m: float


@dataclass(frozen=True)
class Rmc:
    """RMC: time of day (s), valid (status A), latitude/longitude (deg), speed over ground (m/s), course (deg)."""

    time_s: float
    valid: bool
    lat_deg: float
    lon_deg: float
    speed_mps: float
    course_deg: float


@dataclass(frozen=True)
class Vtg:
    """VTG: course over ground, true (deg), and speed (m/s)."""

    course_deg: float
    speed_mps: float


def _time_of_day(text: str) -> float:
    if not text:
        return math.nan
    if len(text) < 6 or not text[:6].isdigit():
        raise NmeaError(f"time {text!r} is not hhmmss[.ss]")
    try:
        seconds = float(text[4:])
    except ValueError:
        raise NmeaError(f"time {text!r} is not hhmmss[.ss]") from None
    hh, mm = int(text[:2]), int(text[2:4])
    if hh > 23 or mm > 59 or not 0 <= seconds < 61:
        raise NmeaRangeError(f"time {text!r} is not a time of day")
    return hh * 3600 + mm * 60 + seconds


def _coord(value: str, hemi: str, deg_digits: int) -> float:
    if not value:
        return math.nan
    what = "latitude" if deg_digits == 2 else "longitude"
    if len(value) < deg_digits + 2 or not value[:deg_digits].isdigit():
        raise NmeaError(f"{what} {value!r} is not {'d' * deg_digits}mm.mmmm")
    try:
        deg = int(value[:deg_digits])
        minutes = float(value[deg_digits:])
    except ValueError:
        raise NmeaError(f"coordinate {value!r} is not (d)ddmm.mmmm") from None
    if not 0 <= minutes < 60:  # also refuses nan and inf
        raise NmeaRangeError(f"coordinate {value!r}: minutes out of range")
    out = deg + minutes / 60.0
    limit = 90.0 if deg_digits == 2 else 180.0
    if out > limit:
        raise NmeaRangeError(f"{what} {out:.6f}° is beyond {limit:g}°")
    allowed = ("N", "S") if deg_digits == 2 else ("E", "W")
    if not hemi:
        raise NmeaError(f"{what} {value!r} has an empty hemisphere field (expected {'/'.join(allowed)})")
    if hemi not in allowed:
        raise NmeaError(f"hemisphere {hemi!r} is not {'/'.join(allowed)}")
    return -out if hemi in ("S", "W") else out


def _num(text: str, kind=float, *, name: str = "value", low: float = -math.inf, high: float = math.inf):
    """A numeric field: empty is NaN (0 for int); ``nan``, ``inf``, a value outside ``[low, high]`` is refused."""
    if text == "":
        return math.nan if kind is float else 0
    try:
        value = kind(text)
    except ValueError:
        raise NmeaError(f"{name} {text!r} is not a number") from None
    if not math.isfinite(value) or not low <= value <= high:
        raise NmeaRangeError(f"{name} {text!r} is out of range [{low:g}, {high:g}]")
    return value


def _speed_knots(text: str) -> float:
    return _num(text, name="speed (knots)", low=0.0, high=MAX_SPEED_KNOTS)


def parse_sentence(line: str) -> Gga | Rmc | Vtg | None:
    """Parse one NMEA 0183 line; None for sentence types other than GGA/RMC/VTG.

    Raises:
        NmeaError: no ``$``, missing or wrong checksum, or a malformed field.
    """
    if not line.isascii():
        raise NmeaNonAsciiError("non-ASCII bytes in the line (noise or binary data)")
    line = line.strip()
    start = line.find("$")
    if start < 0:
        raise NmeaError("no '$' start")
    line = line[start + 1:]
    body, star, check = line.partition("*")
    if not star or len(check) < 2:
        raise NmeaError("no '*hh' checksum")
    try:
        expected = int(check[:2], 16)
    except ValueError:
        raise NmeaError(f"checksum {check[:2]!r} is not hex") from None
    got = nmea_checksum(body)
    if got != expected:
        raise NmeaError(f"checksum mismatch: sentence says {expected:02X}, content gives {got:02X}")
    fields = body.split(",")
    kind = fields[0][-3:]
    try:
        if kind == "GGA":
            f = fields + [""] * (15 - len(fields))
            return Gga(time_s=_time_of_day(f[1]), lat_deg=_coord(f[2], f[3], 2), lon_deg=_coord(f[4], f[5], 3),
                       quality=_num(f[6], int, name="fix quality", low=0, high=9),
                       satellites=_num(f[7], int, name="satellites", low=0, high=999),
                       hdop=_num(f[8], name="HDOP", low=0.0, high=100.0),
                       altitude_m=_num(f[9], name="altitude (m)", low=-1e4, high=1e6))
        if kind == "RMC":
            f = fields + [""] * (13 - len(fields))
            return Rmc(time_s=_time_of_day(f[1]), valid=f[2] == "A", lat_deg=_coord(f[3], f[4], 2),
                       lon_deg=_coord(f[5], f[6], 3), speed_mps=_speed_knots(f[7]) * KNOT_MPS,
                       course_deg=_num(f[8], name="course (deg)", low=0.0, high=360.0))
        if kind == "VTG":
            f = fields + [""] * (10 - len(fields))
            knots = _speed_knots(f[5])
            kmh = _num(f[7], name="speed (km/h)", low=0.0, high=MAX_SPEED_KNOTS * 1.852)
            speed = knots * KNOT_MPS if math.isfinite(knots) else kmh * KMH_MPS
            return Vtg(course_deg=_num(f[1], name="course (deg)", low=0.0, high=360.0), speed_mps=speed)
    except IndexError:
        raise NmeaError(f"{kind} sentence has too few fields") from None
    return None


@dataclass(frozen=True)
class GnssFix:
    """One epoch: time of day (s), position (deg), fix quality, HDOP, speed (m/s, NaN unknown), course (deg)."""

    time_s: float
    lat_deg: float
    lon_deg: float
    quality: int
    hdop: float
    speed_mps: float
    course_deg: float


@dataclass
class NmeaStats:
    """Counts of what the reader met (the CLI prints them).

    ``bad`` counts every refused line; ``non_ascii`` (noise, binary) and ``invalid`` (well-formed but a value out
    of range, e.g. latitude 95° or speed -3 kn) say how many of those were of each kind.
    """

    lines: int = 0
    bad: int = 0
    non_ascii: int = 0
    invalid: int = 0
    ignored: int = 0
    fixes: int = 0
    no_fix: int = 0
    first_error: str = ""


def read_fixes(lines: Iterable[str], *, stats: NmeaStats | None = None, strict: bool = False,
               source: str | Path | None = None) -> Iterator[GnssFix]:
    """Merge GGA/RMC/VTG sentences into fixes: a GGA or RMC with a new time closes the previous epoch.

    Bad sentences are counted in ``stats`` and skipped (a receiver log always has a few torn lines), unless
    ``strict``, where the first one raises :class:`~cropline.errors.InputError` naming the line.
    Epochs without a valid position (GGA quality 0, RMC status V) are counted as ``no_fix`` and not yielded.
    """
    stats = stats if stats is not None else NmeaStats()
    cur: dict = {}

    def flush():
        if not cur:
            return None
        ok = math.isfinite(cur.get("lat", math.nan)) and cur.get("valid", True) and cur.get("quality", 1) > 0
        if not ok:
            stats.no_fix += 1
            return None
        stats.fixes += 1
        return GnssFix(time_s=cur.get("time", math.nan), lat_deg=cur["lat"], lon_deg=cur["lon"],
                       quality=cur.get("quality", 1), hdop=cur.get("hdop", math.nan),
                       speed_mps=cur.get("speed", math.nan), course_deg=cur.get("course", math.nan))

    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        stats.lines += 1
        try:
            s = parse_sentence(line)
        except NmeaError as exc:
            stats.bad += 1
            stats.non_ascii += isinstance(exc, NmeaNonAsciiError)
            stats.invalid += isinstance(exc, NmeaRangeError)
            if not stats.first_error:
                stats.first_error = f"line {number}: {exc}"
            if strict:
                raise InputError(str(exc), path=source, line=number) from None
            continue
        if s is None:
            stats.ignored += 1
            continue
        if isinstance(s, (Gga, Rmc)):
            if cur and "time" in cur and not (cur["time"] == s.time_s):
                fix = flush()
                cur = {}
                if fix is not None:
                    yield fix
            cur["time"] = s.time_s
            if math.isfinite(s.lat_deg):
                cur["lat"], cur["lon"] = s.lat_deg, s.lon_deg
            if isinstance(s, Gga):
                cur["quality"], cur["hdop"] = s.quality, s.hdop
            else:
                cur["valid"] = s.valid
                cur["speed"], cur["course"] = s.speed_mps, s.course_deg
        else:
            cur["speed"], cur["course"] = s.speed_mps, s.course_deg
    fix = flush()
    if fix is not None:
        yield fix


def open_nmea(source: str | Path, *, timeout_s: float = 1.0) -> Iterator[str]:
    """Lines from a log file, or from ``serial:PORT[@BAUD]`` (default 9600 baud) until the port closes."""
    text = str(source)
    if text.startswith("serial:"):
        return _serial_lines(text, timeout_s)
    path = Path(source)
    if not path.is_file():
        raise InputError("no such NMEA log", path=path, hint="give a file or serial:/dev/ttyUSB1@9600")
    check_nmea_file(path)
    return _file_lines(path)


def check_nmea_file(path: str | Path, *, sniff_bytes: int = NMEA_SNIFF_BYTES) -> None:
    """Refuse a file whose first ``sniff_bytes`` hold no valid NMEA sentence (a binary file, a CSV, a photo).

    Raises :class:`~cropline.errors.InputError` naming the file.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            head = fh.read(sniff_bytes)
    except OSError as exc:
        raise InputError(f"cannot read NMEA log: {exc.strerror}", path=path) from None
    if not head.strip():
        raise InputError("is empty, not an NMEA text file", path=path)
    for raw in head.splitlines():
        try:
            parse_sentence(raw.decode("ascii", errors="replace"))
            return
        except NmeaError:
            continue
    binary = b"\0" in head or sum(b > 127 for b in head) > len(head) // 10
    raise InputError(f"not an NMEA text file: no valid NMEA sentence in its first {len(head) // 1024 or 1} KB"
                     + (" (binary content)" if binary else ""), path=path,
                     hint="expected lines like $GPGGA,...*hh from a GNSS receiver")


def _file_lines(path: Path) -> Iterator[str]:
    with path.open("rb") as fh:
        while True:
            raw = fh.readline(MAX_LINE_BYTES)
            if not raw:
                return
            yield raw.decode("ascii", errors="replace")


def _serial_lines(spec: str, timeout_s: float) -> Iterator[str]:
    import serial

    port, _, baud = spec[len("serial:"):].rpartition("@")
    if not port:
        port, baud = spec[len("serial:"):], "9600"
    if not baud.isdigit():
        raise InputError(f"baud rate {baud!r} is not an integer", field="source", hint="serial:/dev/ttyUSB1@9600")
    try:
        ser = serial.serial_for_url(port, baudrate=int(baud), timeout=timeout_s)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InputError(f"cannot open GNSS port {port}: {exc}", field="source") from None
    try:
        while True:
            try:
                raw = ser.readline()
            except (serial.SerialException, OSError):
                return
            if raw:
                yield raw.decode("ascii", errors="replace")
    finally:
        ser.close()


def _ecef(lat_deg: float | np.ndarray, lon_deg: float | np.ndarray, h_m: float | np.ndarray = 0.0) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    n = _A / np.sqrt(1 - _E2 * np.sin(lat) ** 2)
    return np.stack([(n + h_m) * np.cos(lat) * np.cos(lon), (n + h_m) * np.cos(lat) * np.sin(lon),
                     (n * (1 - _E2) + h_m) * np.sin(lat)], axis=-1)


@dataclass(frozen=True)
class ABLine:
    """A straight guidance line from A to B on a local east-north tangent plane at A.

    Attributes:
        a_lat_deg, a_lon_deg: point A (WGS-84, degrees).
        direction_en: shape ``(2,)``, unit vector A→B in (east, north).
        length_m: |AB| on the tangent plane.
        enu_from_ecef: shape ``(3, 3)``, rotation from ECEF to east-north-up at A.
        a_ecef_m: shape ``(3,)``, A in ECEF, m.
        line_offset_mm: the target path is this far to the RIGHT of A→B (e.g. the seed row's 150 mm from a
            stubble row); cross-track error is measured from the shifted line.
    """

    a_lat_deg: float
    a_lon_deg: float
    direction_en: np.ndarray
    length_m: float
    enu_from_ecef: np.ndarray
    a_ecef_m: np.ndarray
    line_offset_mm: float = 0.0

    @classmethod
    def from_points(cls, a: tuple[float, float], b: tuple[float, float], *, line_offset_mm: float = 0.0) -> ABLine:
        """Line through ``a`` and ``b`` given as (lat, lon) in degrees."""
        for name, (lat, lon) in (("A", a), ("B", b)):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise InputError(f"point {name} ({lat}, {lon}) is not a latitude, longitude in degrees",
                                 field=f"--{name.lower()}")
        lat0, lon0 = np.radians(a[0]), np.radians(a[1])
        r = np.array([
            [-np.sin(lon0), np.cos(lon0), 0.0],
            [-np.sin(lat0) * np.cos(lon0), -np.sin(lat0) * np.sin(lon0), np.cos(lat0)],
            [np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)],
        ])
        a_ecef = _ecef(a[0], a[1])
        b_en = (r @ (_ecef(b[0], b[1]) - a_ecef))[:2]
        length = float(np.hypot(*b_en))
        if length < 1.0:
            raise InputError(f"A and B are only {length:.2f} m apart; an A-B line needs them at least 1 m apart",
                             field="--b")
        return cls(a_lat_deg=a[0], a_lon_deg=a[1], direction_en=b_en / length, length_m=length, enu_from_ecef=r,
                   a_ecef_m=a_ecef, line_offset_mm=line_offset_mm)

    def local_en_m(self, lat_deg, lon_deg) -> np.ndarray:
        """(east, north) in m on the tangent plane at A; shape ``(..., 2)``."""
        d = _ecef(np.asarray(lat_deg, dtype=np.float64), np.asarray(lon_deg, dtype=np.float64)) - self.a_ecef_m
        return (d @ self.enu_from_ecef.T)[..., :2]

    def cross_track_mm(self, lat_deg, lon_deg) -> np.ndarray | float:
        """Signed distance from the line, mm, positive = RIGHT of the direction A→B."""
        en = self.local_en_m(lat_deg, lon_deg)
        de, dn = self.direction_en
        right = en[..., 0] * dn - en[..., 1] * de  # cross product: (e, n) × (de, dn), positive to the right
        out = right * 1000.0 - self.line_offset_mm
        return float(out) if np.ndim(out) == 0 else out

    def along_track_m(self, lat_deg, lon_deg) -> np.ndarray | float:
        """Distance along the line from A, m (negative before A)."""
        en = self.local_en_m(lat_deg, lon_deg)
        out = en @ self.direction_en
        return float(out) if np.ndim(out) == 0 else out

    @property
    def bearing_deg(self) -> float:
        """Direction A→B, degrees clockwise from north."""
        bearing = math.degrees(math.atan2(self.direction_en[0], self.direction_en[1])) % 360.0
        return 0.0 if bearing > 360.0 - 1e-9 else bearing

    def point_at(self, along_m: float, right_mm: float = 0.0) -> tuple[float, float]:
        """(lat, lon) of the point ``along_m`` along the line and ``right_mm`` to its right (for tests, replay)."""
        de, dn = self.direction_en
        e = along_m * de + (right_mm + self.line_offset_mm) / 1000.0 * dn
        n = along_m * dn - (right_mm + self.line_offset_mm) / 1000.0 * de
        ecef = self.a_ecef_m + self.enu_from_ecef.T @ np.array([e, n, 0.0])
        return _lat_lon(ecef)


def _lat_lon(ecef: np.ndarray) -> tuple[float, float]:
    x, y, z = ecef
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - _E2))
    for _ in range(6):
        n = _A / math.sqrt(1 - _E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1 - _E2 * n / (n + h)))
    return math.degrees(lat), math.degrees(lon)


def parse_lat_lon(text: str, *, field: str) -> tuple[float, float]:
    """``"LAT,LON"`` in decimal degrees → (lat, lon); InputError naming ``field`` otherwise."""
    try:
        lat_text, lon_text = text.split(",")
        return float(lat_text), float(lon_text)
    except ValueError:
        raise InputError(f"{text!r} is not LAT,LON in decimal degrees", field=field, hint="e.g. 45.00012,7.00034") from None


@dataclass(frozen=True)
class CrossTrackSeries:
    """Cross-track error of a sequence of fixes.

    Attributes:
        time_s: shape ``(N,)``, time of day (s), unwrapped across midnight.
        xte_mm: shape ``(N,)``, signed cross-track error, mm, positive = right of A→B.
        along_m: shape ``(N,)``, distance along the line, m.
        speed_mps: shape ``(N,)``, speed over ground: from RMC/VTG, else from successive positions.
        heading_error_deg: shape ``(N,)``, course minus the line's bearing, wrapped to (−180, 180] (NaN unknown).
        quality: shape ``(N,)``, GGA fix quality.
    """

    time_s: np.ndarray
    xte_mm: np.ndarray
    along_m: np.ndarray
    speed_mps: np.ndarray
    heading_error_deg: np.ndarray
    quality: np.ndarray


def cross_track_series(fixes: Iterable[GnssFix], line: ABLine) -> CrossTrackSeries:
    """Evaluate ``line`` at every fix (see :class:`CrossTrackSeries`)."""
    fx = list(fixes)
    if not fx:
        return CrossTrackSeries(*(np.zeros(0) for _ in range(6)))
    lat = np.array([f.lat_deg for f in fx])
    lon = np.array([f.lon_deg for f in fx])
    t = np.unwrap(np.array([f.time_s for f in fx]), period=86_400.0)
    xte = np.atleast_1d(line.cross_track_mm(lat, lon))
    along = np.atleast_1d(line.along_track_m(lat, lon))
    speed = np.array([f.speed_mps for f in fx])
    if len(fx) > 1 and np.any(~np.isfinite(speed)):
        en = line.local_en_m(lat, lon)
        step = np.hypot(*np.diff(en, axis=0).T)
        dt = np.diff(t)
        derived = np.concatenate(([np.nan], np.where(dt > 0, step / np.where(dt > 0, dt, 1), np.nan)))
        speed = np.where(np.isfinite(speed), speed, derived)
    course = np.array([f.course_deg for f in fx])
    herr = (course - line.bearing_deg + 180.0) % 360.0 - 180.0
    return CrossTrackSeries(time_s=t, xte_mm=xte, along_m=along, speed_mps=speed, heading_error_deg=herr,
                            quality=np.array([f.quality for f in fx]))


def write_cross_track_csv(series: CrossTrackSeries, path: str | Path) -> Path:
    """CSV with one row per fix: time_s, xte_mm, along_m, speed_mps, heading_error_deg, quality (written atomically)."""
    import csv

    from cropline.fileio import atomic_open

    with atomic_open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "xte_mm", "along_m", "speed_mps", "heading_error_deg", "quality"])
        for row in zip(series.time_s, series.xte_mm, series.along_m, series.speed_mps, series.heading_error_deg,
                       series.quality, strict=True):
            w.writerow([f"{row[0]:.3f}", f"{row[1]:.1f}", f"{row[2]:.3f}", f"{row[3]:.3f}", f"{row[4]:.2f}",
                        int(row[5])])
    return Path(path)


def send_cross_track(fixes: Iterable[GnssFix], line: ABLine, spec: str) -> Iterator[GnssFix]:
    """Pass ``fixes`` through, sending each one's cross-track error as an offset frame flagged ``SOURCE_GNSS``.

    This is GNSS used as the offset source on its own: the controller sees the implement's deviation from the
    A-B line exactly as it would see a vision offset from the row.
    """
    from cropline.control.protocol import OffsetFlags, OffsetMessage
    from cropline.control.transport import open_transport

    tx = open_transport(spec)
    try:
        for seq, fix in enumerate(fixes):
            herr = math.nan
            if math.isfinite(fix.course_deg):
                herr = (fix.course_deg - line.bearing_deg + 180.0) % 360.0 - 180.0
            speed = fix.speed_mps if math.isfinite(fix.speed_mps) and 0 <= fix.speed_mps < 65 else math.nan
            tx.send(OffsetMessage(offset_mm=float(line.cross_track_mm(fix.lat_deg, fix.lon_deg)),
                                  heading_deg=herr, confidence=1.0,
                                  speed_mps=speed, seq=seq % 2**32, timestamp_s=max(fix.time_s, 0.0),
                                  flags=OffsetFlags.SOURCE_GNSS))
            yield fix
    finally:
        tx.close()


def plot_cross_track(series: CrossTrackSeries, path: str | Path, title: str = "") -> Path:
    """Cross-track error against distance along A→B (and speed), as a PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cropline.fileio import atomic_path

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    ax1.plot(series.along_m, series.xte_mm, "-", lw=1.2, color="tab:blue")
    ax1.axhline(0, color="k", lw=0.6)
    x = series.xte_mm[np.isfinite(series.xte_mm)]
    stats = f"mean {x.mean():+.1f} mm, RMS {np.sqrt(np.mean(x * x)):.1f} mm" if x.size else "no fixes"
    ax1.set_ylabel("cross-track error (mm, + = right of A→B)")
    ax1.set_title((title + ": " if title else "") + stats, fontsize=9)
    ax2.plot(series.along_m, series.speed_mps, "-", lw=1, color="tab:green")
    ax2.set_ylabel("speed (m/s)")
    ax2.set_xlabel("distance along A→B (m)")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return Path(path)

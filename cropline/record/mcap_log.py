"""An MCAP log of a run, written as the run goes, and the readers that take it back.

``cropline offset VIDEO --out run/ --log run.mcap`` adds :class:`McapLogger` to the run's observers. The file
holds the channels of :mod:`cropline.record.messages` (Foxglove's schemas, JSON encoded) and opens in Foxglove
as it is. Each frame's messages go into one chunk (zstd) that is written and flushed before the next frame, and
the file is fsynced about once a second: a killed run keeps every frame up to the last flush. Such a file has no
summary section (no footer); :func:`iter_messages` and everything built on it read it anyway, record by record
(``mcap``'s :class:`~mcap.stream_reader.StreamReader`), and stop at the first incomplete record.

The ``mcap`` package (extra ``[mcap]``) is imported only when a log is written or read.
"""

from __future__ import annotations

import contextlib
import json
import os
import struct
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cropline.errors import InputError
from cropline.offset.run import CSV_COLUMNS, RunObserver, RunSummary
from cropline.record.messages import CHANNELS, TOPIC_OFFSET, RunEncoder, csv_row_from_record, schema_bytes

PROFILE = ""  # no ROS profile: JSON messages under JSON schemas (what Foxglove reads natively)
LIBRARY = "cropline"


def _import_mcap():
    try:
        import mcap.writer  # noqa: F401
        from mcap.stream_reader import StreamReader  # noqa: F401
    except ImportError as exc:
        raise InputError("MCAP logging needs the mcap package",
                         hint="pip install 'cropline[mcap]'  (mcap, zstandard, lz4)") from exc
    import mcap

    return mcap


class McapLogger(RunObserver):
    """Observer that writes the run's channels into an MCAP file (see the module docstring).

    ``path``: the file (created at the run's first frame). ``every`` / ``quality``: images and annotations of every
    ``every``-th frame, JPEG quality (see :class:`~cropline.record.messages.RunEncoder`); ``encoder``: share one with
    a live server so a frame is encoded once. ``compression``: ``"zstd"``, ``"lz4"`` or ``"none"`` per chunk.
    """

    name = "mcap log"

    def __init__(self, path: str | Path, *, every: int = 1, quality: int = 75, encoder: RunEncoder | None = None,
                 compression: str = "zstd", fsync_interval_s: float = 1.0) -> None:
        self.path = Path(path)
        self.encoder = encoder or RunEncoder(every=every, quality=quality)
        self.compression = compression
        self.fsync_interval_s = fsync_interval_s
        self._fh = None
        self._writer = None
        self._channel_ids: dict[str, int] = {}
        self._counts: Counter = Counter()
        self._last_sync = 0.0
        self._chunked = True

    def start(self, info: dict) -> None:
        mcap = _import_mcap()
        from mcap.writer import CompressionType, Writer

        self.encoder.start(info)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                       "none": CompressionType.NONE}[self.compression]
        # mcap >= 1.6 has Writer.flush(), which closes the chunk in progress: one chunk per frame, with indexes.
        # Without it, unchunked records go to the file as they are added.
        self._chunked = hasattr(Writer, "flush")
        self._writer = Writer(self._fh, compression=compression, use_chunking=self._chunked,
                              chunk_size=64 * 1024 * 1024)
        self._writer.start(profile=PROFILE, library=f"{LIBRARY} (mcap {getattr(mcap, '__version__', '?')})")
        for topic, schema_name in CHANNELS.items():
            sid = self._writer.register_schema(schema_name, "jsonschema", schema_bytes(schema_name))
            self._channel_ids[topic] = self._writer.register_channel(topic, "json", sid)
        self._writer.add_metadata("cropline.run", {
            "source": str(info.get("source", "")), "width": str(info.get("width", "")),
            "height": str(info.get("height", "")), "fps": str(info.get("fps", "")),
            "config": json.dumps(info.get("config") or {}, default=str),
            "log_every": str(self.encoder.every), "jpeg_quality": str(self.encoder.quality)})
        for topic, data in self.encoder.static:
            self._add(topic, data, self.encoder.t0_ns)
        self._flush(force_sync=True)

    def _add(self, topic: str, data: bytes, t_ns: int) -> None:
        self._counts[topic] += 1
        self._writer.add_message(self._channel_ids[topic], log_time=t_ns, data=data, publish_time=t_ns,
                                 sequence=self._counts[topic])

    def _flush(self, force_sync: bool = False) -> None:
        if self._chunked:
            self._writer.flush()
        self._fh.flush()
        now = time.monotonic()
        if force_sync or now - self._last_sync > self.fsync_interval_s:
            os.fsync(self._fh.fileno())
            self._last_sync = now

    def frame(self, image_bgr: np.ndarray | None, result, row: dict) -> None:
        if self._writer is None:
            return
        fm = self.encoder.frame(image_bgr, result, row)
        for topic, data in fm.messages:
            self._add(topic, data, fm.t_ns)
        self._flush()

    def close(self, summary: RunSummary) -> None:
        if self._writer is None:
            return
        self._writer.finish()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self._fh.close()
        self._writer = None
        summary.outputs["mcap"] = str(self.path)
        summary.extra["mcap"] = {"path": str(self.path), "bytes": self.path.stat().st_size,
                                 "messages": dict(self._counts)}


# --- reading ---------------------------------------------------------------------------------------------------------

@dataclass
class McapMessage:
    topic: str
    schema: str
    log_time_ns: int
    data: bytes

    def json(self) -> dict:
        return json.loads(self.data)


@dataclass
class McapContents:
    """What :func:`scan_mcap` found: channels (topic → schema name), message counts, times, completeness."""

    path: Path
    channels: dict[str, str] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)
    start_ns: int | None = None
    end_ns: int | None = None
    complete: bool = False  # the file ends with a footer (the writer finished)
    problem: str = ""  # why reading stopped early, when it did
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    bytes: int = 0

    @property
    def duration_s(self) -> float:
        return 0.0 if self.start_ns is None else (self.end_ns - self.start_ns) / 1e9


def iter_messages(path: str | Path, *, topics: tuple[str, ...] | None = None,
                  contents: McapContents | None = None) -> Iterator[McapMessage]:
    """The messages of an MCAP file in file order, also from a file whose writer never finished.

    ``contents`` (optional) is filled as the file is read: channels, counts, whether a footer was found, and why
    reading stopped early (a truncated last record is where a killed writer stopped; it is not an error).
    """
    _import_mcap()
    from mcap.exceptions import McapError
    from mcap.records import Channel, DataEnd, Footer, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    path = Path(path)
    info = contents if contents is not None else McapContents(path)
    info.path, info.bytes = path, path.stat().st_size
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as fh:
        try:
            records = StreamReader(fh, record_size_limit=1 << 30).records  # a cut length field reads as huge
        except TypeError:  # mcap < 1.2 has no record_size_limit
            records = StreamReader(fh).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, struct.error, EOFError, ValueError, OSError) as exc:
                if not channels and not isinstance(exc, (struct.error, EOFError)) and "magic" in str(exc):
                    raise InputError(f"not an MCAP file ({exc})", path=path) from None
                info.problem = ("the file ends without a summary (the writer did not finish: a killed run)"
                                if type(exc).__name__ == "EndOfFile" else
                                f"the last record is incomplete ({type(exc).__name__}: {exc}): a killed run")
                break
            except Exception as exc:  # noqa: BLE001 - a cut chunk fails in its decompressor; stop there
                info.problem = f"the last chunk is incomplete ({type(exc).__name__}: {exc}): a killed run"
                break
            if isinstance(record, Schema):
                schemas[record.id] = record.name
            elif isinstance(record, Channel):
                channels[record.id] = (record.topic, schemas.get(record.schema_id, ""))
                info.channels[record.topic] = schemas.get(record.schema_id, "")
            elif isinstance(record, Metadata):
                info.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Message):
                topic, schema = channels.get(record.channel_id, ("?", ""))
                info.counts[topic] += 1
                t = record.log_time
                info.start_ns = t if info.start_ns is None else min(info.start_ns, t)
                info.end_ns = t if info.end_ns is None else max(info.end_ns, t)
                if topics is None or topic in topics:
                    yield McapMessage(topic, schema, t, record.data)
            elif isinstance(record, (DataEnd, Footer)):
                info.complete = True


def scan_mcap(path: str | Path) -> McapContents:
    """Channels, message counts, time span and completeness of an MCAP file (reads it through)."""
    info = McapContents(Path(path))
    for _ in iter_messages(path, contents=info, topics=()):
        pass
    return info


def read_offsets_mcap(path: str | Path) -> list[dict[str, str]]:
    """The ``/cropline/offset`` messages of a log as ``offsets.csv`` rows (same columns, text cells).

    Numbers come back in their shortest exact form (``-0.41`` stays ``-0.41``; ``12.30`` reads ``12.3``), so a
    score computed from these rows equals the one from the run's CSV.
    """
    rows = []
    for msg in iter_messages(path, topics=(TOPIC_OFFSET,)):
        rows.append(csv_row_from_record(msg.json(), CSV_COLUMNS))
    if not rows:
        raise InputError(f"no {TOPIC_OFFSET} messages in this MCAP file", path=path,
                         hint="is it a log written by `cropline offset --log`?")
    return rows


def write_offsets_csv(rows: list[dict[str, str]], path: str | Path) -> Path:
    """Write rows (as from :func:`read_offsets_mcap`) as an ``offsets.csv``."""
    import csv

    path = Path(path)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    return path


@contextlib.contextmanager
def run_offsets_csv(path: str | Path) -> Iterator[Path]:
    """An ``offsets.csv`` for a run given as its CSV (yielded as it is) or as its MCAP log (a temporary CSV).

    How ``cropline eval offset`` takes either: the scoring reads the CSV, whichever it came from.
    """
    path = Path(path)
    if path.suffix.lower() != ".mcap":
        yield path
        return
    rows = read_offsets_mcap(path)
    with tempfile.TemporaryDirectory(prefix="cropline-mcap-") as tmp:
        yield write_offsets_csv(rows, Path(tmp) / f"{path.stem}.offsets.csv")

"""Safe output: one rule for every file and folder cropline writes.

* Atomic: every output file is written to a temporary name in the same folder and renamed into place, so a killed
  run never leaves a half-written CSV, checkpoint or camera file that looks complete. Long runs that must keep
  what they did when killed stream into their folder instead (:func:`stream_dir`) and mark it incomplete.
* Inputs are sacred: the CLI registers every input path of the command (:func:`protect`); no write, replace or
  ``--force`` may be, contain or lie inside one of them (:func:`check_output`, enforced again at every write).
* ``--force`` replaces only what cropline wrote: every output folder carries a marker file (:data:`MARKER`); a
  folder without it is a user's folder and is never deleted. A single output file may be replaced with ``force``.
* No surprises in the path: a symlinked output is refused (it would be replaced, not followed); a parent that is
  a file, read-only, a kernel filesystem or a name too long is an error before any work is done.
* Temporary names carry the writer's pid; a rerun removes those whose writer is dead (a killed run's leftovers).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from cropline.errors import InputError

MARKER = ".cropline-output"  # in every output folder: what wrote it, and whether it finished
_PROTECTED: list[Path] = []  # the running command's inputs (set by the CLI)
_KERNEL_FS = (Path("/proc"), Path("/sys"), Path("/dev"))


def protect(paths: Iterable[str | Path]) -> None:
    """Register the command's input paths: no output may be, contain or lie inside one of them."""
    _PROTECTED.clear()
    for p in paths:
        with contextlib.suppress(OSError, ValueError):
            _PROTECTED.append(Path(p).resolve())


def protected() -> list[Path]:
    return list(_PROTECTED)


def _resolved(path: Path) -> Path:
    return path.parent.resolve() / path.name if path.name else path.resolve()


def _overlap(out: Path, inputs: Iterable[Path]) -> tuple[Path, str] | None:
    for inp in inputs:
        if out == inp:
            return inp, "is"
        if out in inp.parents:
            return inp, "contains"
        if inp in out.parents and inp.is_dir():
            return inp, "lies inside"
    return None


def check_output(path: str | Path, *, inputs: Iterable[str | Path] = (), force: bool = False,
                 option: str = "--out") -> Path:
    """Check an output path before any work: the whole rule of this module, with the option named.

    Returns the path (unchanged: the path printed is the path written). Raises :class:`InputError`.
    """
    path = Path(path)
    if str(path) == "" or path.name in ("", ".", ".."):
        raise InputError("not a usable output name", path=path, field=option)
    for part in path.parts:
        if len(part.encode()) > 255:
            raise InputError(f"a path component is {len(part.encode())} bytes long (the limit is 255)",
                             path=str(path)[:80] + "...", field=option)
    if len(str(path).encode()) > 4000:
        raise InputError("the path is longer than 4000 bytes", path=str(path)[:80] + "...", field=option)
    if path.is_symlink():
        raise InputError("is a symbolic link; give the real path (an output would replace the link)",
                         path=path, field=option)
    try:
        real = _resolved(path)
    except (OSError, RuntimeError) as exc:
        raise InputError(f"cannot resolve this path ({exc.__class__.__name__})", path=path, field=option) from None
    hit = _overlap(real, [*(Path(p).resolve() for p in inputs), *_PROTECTED])
    if hit is not None:
        inp, how = hit
        raise InputError(f"{how} the input {inp}; refusing to write there (with or without --force)",
                         path=path, field=option, hint="choose an output outside the inputs")
    if any(real == k or k in real.parents for k in _KERNEL_FS):
        raise InputError("is on a kernel filesystem; choose a normal folder", path=path, field=option)
    ancestor = real.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"cannot create it: {ancestor} is a file, not a folder", path=path, field=option)
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"cannot write in {ancestor} (permission denied or read-only)", path=path, field=option)
    if real.exists():
        if real.is_dir() and any(real.iterdir()):
            if not force:
                raise InputError("already exists; refusing to overwrite it", path=path, field=option,
                                 hint="pass --force to replace an earlier cropline output")
            if not (real / MARKER).exists():
                raise InputError("is a folder cropline did not write (no marker file); --force replaces only "
                                 "cropline's own outputs", path=path, field=option, hint="choose a new folder")
        elif real.is_file() and not force:
            raise InputError("already exists; refusing to overwrite it", path=path, field=option,
                             hint="pass --force to replace it")
        if real.exists() and not os.access(real, os.W_OK):
            raise InputError("exists and is not writable", path=path, field=option)
    return path


def _guard(path: Path) -> None:
    """Refuse a write that would touch a registered input (the last line of defence)."""
    hit = _overlap(_resolved(path), _PROTECTED)
    if hit is not None:
        raise InputError(f"{hit[1]} the input {hit[0]}; refusing to write there", path=path)


def _tmp_prefix(name: str) -> str:
    return f".{name}.{os.getpid()}."


_TMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[^.]+\.tmp(\.[^.]*)?$")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale_temps(folder: str | Path, name: str | None = None) -> list[Path]:
    """Remove temporary outputs in ``folder`` left by killed runs (their writer's pid is gone)."""
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    with contextlib.suppress(OSError):
        for entry in folder.iterdir():
            m = _TMP_RE.match(entry.name)
            if m is None or (name is not None and m.group("name") not in (name, Path(name).stem)):
                continue
            if _pid_alive(int(m.group("pid"))):
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    entry.unlink()
            removed.append(entry)
    return removed


def write_marker(folder: Path, **fields) -> None:
    """Mark ``folder`` as a cropline output (``complete`` etc. in ``fields``); see :data:`MARKER`."""
    info = {"written_by": "cropline", "time": time.strftime("%Y-%m-%dT%H:%M:%S"), **fields}
    tmp = folder / f"{MARKER}.tmp"
    tmp.write_text(json.dumps(info) + "\n")
    os.replace(tmp, folder / MARKER)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish(tmp: str | Path, *, directory: bool = False) -> None:
    """Give a temporary file or folder the permissions a plain ``open``/``mkdir`` would have (mkstemp uses 0600)."""
    os.chmod(tmp, (0o777 if directory else 0o666) & ~_umask())


def check_writable(path: str | Path, *, force: bool) -> Path:
    """Refuse to overwrite an existing file or non-empty folder unless ``force`` (and never an input).

    With ``force`` a non-empty folder is replaced only if cropline wrote it (it holds :data:`MARKER`).
    """
    path = Path(path)
    _guard(path)
    if path.is_symlink():
        raise InputError("is a symbolic link; give the real path (an output would replace the link)", path=path)
    if path.exists():
        if path.is_dir() and not any(path.iterdir()):
            return path
        if not force:
            raise InputError("already exists; refusing to overwrite it", path=path, hint="pass --force to replace it")
        if path.is_dir() and not (path / MARKER).exists():
            raise InputError("is a folder cropline did not write (no marker file); --force replaces only "
                             "cropline's own outputs", path=path, hint="choose a new folder")
    return path


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w", **kwargs) -> Iterator[IO]:
    """Open ``path`` for writing through a temporary file that is renamed into place on success."""
    path = Path(path)
    _guard(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path.parent, path.name)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path.name), suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        _publish(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; renamed onto ``path`` when the block succeeds.

    For writers that want a file name (``cv2.imwrite``, ``torch.save``, ``cv2.VideoWriter``). The
    temporary name keeps the suffix so that writers which pick a format by extension still work.
    """
    path = Path(path)
    _guard(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path.parent, path.stem)
    fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path.stem), suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        _publish(tmp_path)
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


@contextlib.contextmanager
def atomic_dir(path: str | Path, *, force: bool) -> Iterator[Path]:
    """Build a folder under a temporary name and move it into place on success.

    An existing folder is replaced only with ``force`` and only if cropline wrote it; on failure the old folder
    is untouched.
    """
    path = Path(path)
    check_writable(path, force=force)
    path.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(path.parent, path.name)
    tmp = Path(tempfile.mkdtemp(prefix=_tmp_prefix(path.name), suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        write_marker(tmp, complete=True)
        _publish(tmp, directory=True)
        if path.exists():
            old = path.with_name(f"{_tmp_prefix(path.name)}old.tmp")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def stream_dir(path: str | Path, *, force: bool, command: str = "") -> Iterator[Path]:
    """An output folder written in place as the run goes, so a killed run keeps every frame written so far.

    The folder's :data:`MARKER` says ``"complete": false`` until the block ends normally; a reader (and a
    person) can tell a partial run. An earlier cropline output is replaced with ``force`` (never a user's
    folder). The caller flushes its files as it writes them.
    """
    path = Path(path)
    check_writable(path, force=force)
    if path.exists() and any(path.iterdir()):
        shutil.rmtree(path)
    path.mkdir(parents=True, exist_ok=True)
    write_marker(path, command=command, complete=False, pid=os.getpid())
    _publish(path, directory=True)
    yield path
    write_marker(path, command=command, complete=True)


def output_complete(path: str | Path) -> bool | None:
    """Whether a cropline output folder finished (``None``: not a cropline folder or no marker)."""
    marker = Path(path) / MARKER
    try:
        return bool(json.loads(marker.read_text()).get("complete"))
    except (OSError, ValueError, AttributeError):
        return None


def read_text(path: str | Path, kind: str, *, name: str = "it", error: type[InputError] = InputError) -> str:
    """A user's text file (``kind``: "CSV", "YAML" …) as a string, or ``error`` naming the file (and the line):
    missing, a folder, unreadable (``cannot read {name}: …``), not UTF-8 or holding NUL bytes (binary content).
    A UTF-8 byte-order mark is dropped."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error("file not found", path=path) from None
    except IsADirectoryError:
        raise error(f"is a folder, not a {kind} file", path=path) from None
    except OSError as exc:
        raise error(f"cannot read {name}: {exc.strerror}", path=path) from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"not a text {kind} file (binary content)", path=path,
                    line=data[:exc.start].count(b"\n") + 1) from None
    if "\0" in text:
        raise error(f"not a text {kind} file (binary content: NUL bytes)", path=path,
                    line=text[:text.index("\0")].count("\n") + 1)
    return text


#: A video writer is not opened with less than this free on its disk: OpenCV's writer fails silently when the
#: disk fills, leaving a cut video behind (``cropline offset`` also stops its video with more to spare, see
#: :data:`cropline.offset.run.VIDEO_RESERVE_BYTES`).
VIDEO_MIN_FREE_BYTES = 8 << 20


def free_bytes(folder: str | Path) -> float:
    """Free space on ``folder``'s disk for an unprivileged writer; infinite when it cannot be told."""
    try:
        return float(shutil.disk_usage(folder).free)
    except OSError:
        return math.inf


def open_video_writer(path: str | Path, fourcc: str, fps: float, size_wh: tuple[int, int]):
    """``cv2.VideoWriter`` for ``path``, or an error that says why not: the disk is (nearly) full or the folder
    is not writable (:class:`~cropline.errors.StorageError`), else this OpenCV build cannot encode ``fourcc``.
    OpenCV only says "not opened", and would say nothing at all when a full disk cuts the video later."""
    import cv2

    from cropline.errors import CroplineError, StorageError

    path = Path(path)
    free = free_bytes(path.parent)
    if free < VIDEO_MIN_FREE_BYTES:
        raise StorageError(f"only {free / 2**20:.1f} MB free on the disk: no room for a video "
                           f"(at least {VIDEO_MIN_FREE_BYTES >> 20} MB)", path=path)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), float(fps), tuple(size_wh))
    if writer.isOpened():
        return writer
    if not os.access(path.parent, os.W_OK):
        raise StorageError("the folder is not writable", path=path.parent)
    raise CroplineError(f"OpenCV could not open a {fourcc} video writer", path=path,
                        hint="this OpenCV build lacks the FFMPEG backend")


def decoded_frame_count(path: str | Path) -> int:
    """How many frames a written video holds, by reading them all (a container's own count, which
    :func:`cropline.calib.selfcal.video_frame_count` gives fast, can be wrong for a video cut short); 0 when it
    cannot be opened."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        n = 0
        while cap.isOpened() and cap.grab():
            n += 1
        return n
    finally:
        cap.release()

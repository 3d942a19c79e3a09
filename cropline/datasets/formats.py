"""Label files: YOLO txt, LabelImg Pascal VOC XML and per-plant point lists; reading, writing, paths.

* **YOLO txt**: one ``class cx cy w h`` line per box, centre and size normalised by the image width/height,
  written with 6 decimals (1e-6 of a 10,000 px image is 0.01 px). A missing label file means "no objects".
* **VOC XML** (as LabelImg writes it): ``<object><name>`` and ``<bndbox>`` with ``xmin ymin xmax ymax``.
  The values are read as pixel *corners* in the frame of :mod:`cropline.datasets.boxes` (LabelImg's own
  convention: its YOLO↔VOC converter neither adds nor subtracts 1), and written as rounded integers like
  LabelImg does, so VOC → YOLO → VOC returns the same integers.
* **Points**: one ``x,y`` line per plant in pixels (the layout of ``maize_uav/points``); spaces also accepted.

Every reader has a lenient form (``parse_*``) that returns the good lines plus :class:`~.issues.Issue` s with
file and line, and a strict form (``read_*``) that raises the first problem as an ``InputError``.

Paths: ``label_path_for_image`` follows YOLOv5/ultralytics (replace the last ``images`` folder by ``labels``,
suffix ``.txt``); ``voc_path_for_image`` uses ``annotations`` the same way. The dataset YAML reader
:func:`load_dataset_yaml` lives in :mod:`cropline.datasets.layout` and is re-exported here.
"""

from __future__ import annotations

import contextlib
import math
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from xml.parsers import expat

import numpy as np

from cropline.datasets.boxes import ImageBoxes, xywhn_to_xyxy_px, xyxy_px_to_xywhn
from cropline.datasets.issues import WARNING, Issue, make_issue, raise_first
from cropline.datasets.layout import DatasetSpec, load_dataset_yaml, write_dataset_yaml
from cropline.errors import InputError
from cropline.fileio import atomic_open

__all__ = [
    "DatasetSpec", "YoloLabels", "VocAnnotation", "load_dataset_yaml", "write_dataset_yaml",
    "label_path_for_image", "voc_path_for_image", "points_path_for_image",
    "parse_yolo_labels", "parse_yolo_labels_with_lines", "read_yolo_labels", "write_yolo_labels", "yolo_to_boxes", "boxes_to_yolo",
    "parse_voc_xml", "read_voc_xml", "write_voc_xml", "parse_points", "read_points", "write_points",
    "read_class_names",
]

#: Decimals written for YOLO coordinates (normalised units).
YOLO_DECIMALS = 6
#: Slack for YOLO coordinates just outside ``[0, 1]`` from the text rounding of other tools.
YOLO_BOUNDS_TOLERANCE = 1e-6


def open_for_write(path: str | Path, mode: str = "w", *, atomic: bool = True, **kwargs):
    """``atomic_open`` by default; a plain ``open`` (parents created) with ``atomic=False``.

    The plain form is for files written inside a folder that is itself built atomically
    (:func:`cropline.fileio.atomic_dir`): a per-file rename and fsync for each of thousands of label files
    would only slow the run down, and the folder appears only when complete anyway.
    """
    if atomic:
        return atomic_open(path, mode, **kwargs)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return contextlib.closing(open(path, mode, **kwargs))


# --------------------------------------------------------------------------------------------------- paths
def _swap_folder(image_path: Path, folder: str, suffix: str) -> Path:
    parts = list(image_path.parts)
    for i in range(len(parts) - 2, -1, -1):  # the last 'images' *folder*, never the file name itself
        if parts[i] == "images":
            parts[i] = folder
            return Path(*parts).with_suffix(suffix)
    return image_path.with_suffix(suffix)


def label_path_for_image(img_path: str | Path) -> Path:
    """The YOLO label file of an image: the last ``images`` folder becomes ``labels``, the suffix ``.txt``.

    ``data/images/train/a.jpg`` → ``data/labels/train/a.txt``. Without an ``images`` folder in the path the
    label sits beside the image (``a.jpg`` → ``a.txt``), as in YOLOv5.
    """
    return _swap_folder(Path(img_path), "labels", ".txt")


def voc_path_for_image(img_path: str | Path) -> Path:
    """The VOC XML of an image: ``images`` → ``annotations``, suffix ``.xml`` (beside the image without one)."""
    return _swap_folder(Path(img_path), "annotations", ".xml")


def points_path_for_image(img_path: str | Path) -> Path:
    """The point-label file of an image: ``images`` → ``points``, suffix ``.txt`` (the maize_uav layout)."""
    return _swap_folder(Path(img_path), "points", ".txt")


def read_class_names(path: str | Path) -> tuple[str, ...]:
    """Class names from a ``classes.txt`` (one per line, as LabelImg writes next to YOLO labels)."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read class names: {exc.strerror}", path=path) from None
    except UnicodeDecodeError:
        raise InputError("not a text file of class names (binary content)", path=path) from None
    names = tuple(line.strip() for line in lines if line.strip())
    if not names:
        raise InputError("no class names in file", path=path)
    return names


# ---------------------------------------------------------------------------------------------------- YOLO
@dataclass(frozen=True)
class YoloLabels:
    """The boxes of one YOLO label file.

    Attributes:
        class_id: shape ``(N,)`` int64.
        xywhn: shape ``(N, 4)`` float64, ``(cx, cy, w, h)`` normalised by the image width/height.

    Unpacks like a pair: ``class_id, xywhn = read_yolo_labels(path)``.
    """

    class_id: np.ndarray
    xywhn: np.ndarray

    def __post_init__(self) -> None:
        cls = np.asarray(self.class_id, dtype=np.int64).reshape(-1)
        xywhn = np.asarray(self.xywhn, dtype=np.float64)
        xywhn = xywhn.reshape(-1, 4) if xywhn.size else np.zeros((0, 4))
        if len(cls) != len(xywhn):
            raise ValueError(f"YoloLabels: {len(cls)} class ids but {len(xywhn)} boxes")
        object.__setattr__(self, "class_id", cls)
        object.__setattr__(self, "xywhn", xywhn)

    def __len__(self) -> int:
        return len(self.class_id)

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.class_id, self.xywhn))


def parse_yolo_labels(path: str | Path, *, num_classes: int | None = None,
                      missing_ok: bool = True) -> tuple[YoloLabels, list[Issue]]:
    """Read a YOLO label file, keeping the good lines and reporting each bad one with its line number.

    A line is bad when it does not have 5 fields, a field is not a number, the class is not a non-negative
    integer (or not below ``num_classes``), the width or height is zero or negative, or the box leaves the
    image. Bad lines are dropped; the rest are returned.
    """
    labels, _, issues = parse_yolo_labels_with_lines(path, num_classes=num_classes, missing_ok=missing_ok)
    return labels, issues


def parse_yolo_labels_with_lines(path: str | Path, *, num_classes: int | None = None,
                                 missing_ok: bool = True) -> tuple[YoloLabels, np.ndarray, list[Issue]]:
    """:func:`parse_yolo_labels` plus the 1-based line number of each kept box, shape ``(N,)`` int64."""
    path = Path(path)
    issues: list[Issue] = []
    none = YoloLabels(np.zeros(0), np.zeros((0, 4))), np.zeros(0, dtype=np.int64)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if missing_ok:
            return *none, issues
        return *none, [make_issue("missing-label", "label file not found", path)]
    except (OSError, UnicodeDecodeError) as exc:
        return *none, [make_issue("unreadable-label", f"cannot read: {exc}", path)]
    classes: list[int] = []
    rows: list[tuple[float, float, float, float]] = []
    lines: list[int] = []
    for line_no, raw in enumerate(text.splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        problem = _yolo_line_problem(fields, num_classes)
        if problem is not None:
            issues.append(make_issue(problem[0], problem[1], path, line_no))
            continue
        classes.append(int(float(fields[0])))
        rows.append(tuple(float(v) for v in fields[1:]))  # type: ignore[arg-type]
        lines.append(line_no)
    labels = YoloLabels(np.array(classes, dtype=np.int64), np.array(rows, dtype=np.float64))
    return labels, np.array(lines, dtype=np.int64), issues


def _yolo_line_problem(fields: Sequence[str], num_classes: int | None) -> tuple[str, str] | None:
    if len(fields) != 5:
        return "field-count", f"expected 5 fields 'class cx cy w h', got {len(fields)}"
    try:
        values = [float(v) for v in fields]
    except ValueError:
        return "not-a-number", f"not all fields are numbers: {' '.join(fields)!r}"
    if not all(math.isfinite(v) for v in values):
        return "not-a-number", f"non-finite value in {' '.join(fields)!r}"
    cls, cx, cy, w, h = values
    if cls < 0 or cls != int(cls):
        return "bad-class", f"class must be a non-negative integer, got {fields[0]!r}"
    if num_classes is not None and int(cls) >= num_classes:
        return "unknown-class", f"class {int(cls)} is not below the number of classes ({num_classes})"
    for name, size in (("width", w), ("height", h)):
        if size < 0:
            return "negative-size", f"negative {name} {size:g}"
        if size == 0:
            return "zero-size", f"zero {name}"
    tol = YOLO_BOUNDS_TOLERANCE
    if cx - w / 2 < -tol or cy - h / 2 < -tol or cx + w / 2 > 1 + tol or cy + h / 2 > 1 + tol:
        return "outside-image", f"box (cx {cx:g}, cy {cy:g}, w {w:g}, h {h:g}) leaves the image [0, 1]"
    return None


def read_yolo_labels(path: str | Path, *, num_classes: int | None = None, missing_ok: bool = True) -> YoloLabels:
    """Strict :func:`parse_yolo_labels`: raises ``InputError`` (file and line) on the first bad line.

    A missing file returns no boxes (YOLO's convention for a background image) unless ``missing_ok=False``.
    """
    labels, issues = parse_yolo_labels(path, num_classes=num_classes, missing_ok=missing_ok)
    raise_first(issues)
    return labels


def write_yolo_labels(path: str | Path, labels: YoloLabels | tuple[np.ndarray, np.ndarray], *,
                      atomic: bool = True) -> None:
    """Write one YOLO label file atomically (an empty file for an image without objects).

    ``atomic=False`` writes in place, for files inside a folder built atomically (:func:`open_for_write`).
    """
    if not isinstance(labels, YoloLabels):
        labels = YoloLabels(*labels)
    fmt = f"{{:d}} {{:.{YOLO_DECIMALS}f}} {{:.{YOLO_DECIMALS}f}} {{:.{YOLO_DECIMALS}f}} {{:.{YOLO_DECIMALS}f}}\n"
    with open_for_write(path, "w", atomic=atomic, encoding="utf-8") as fh:
        for cls, (cx, cy, w, h) in zip(labels.class_id, labels.xywhn, strict=True):
            fh.write(fmt.format(int(cls), cx, cy, w, h))


def yolo_to_boxes(labels: YoloLabels, image_wh_px: tuple[int, int]) -> ImageBoxes:
    return ImageBoxes(xywhn_to_xyxy_px(labels.xywhn, image_wh_px), labels.class_id, image_wh_px)


def boxes_to_yolo(boxes: ImageBoxes) -> YoloLabels:
    return YoloLabels(boxes.class_id, xyxy_px_to_xywhn(boxes.xyxy_px, boxes.image_wh_px))


# ----------------------------------------------------------------------------------------------------- VOC
@dataclass(frozen=True)
class VocAnnotation:
    """The content of one LabelImg/Pascal VOC XML file.

    Attributes:
        filename: the ``<filename>`` element (the image's file name), ``""`` when absent.
        image_wh_px: ``<size>`` as ``(width, height)``, ``None`` when absent.
        names: class name of each object, length ``N``.
        xyxy_px: shape ``(N, 4)`` float64 corners in pixels (module docstring for the convention).
        difficult: shape ``(N,)`` bool, VOC's ``<difficult>`` flag.
        line_no: shape ``(N,)`` int64, line of each ``<object>`` in the file (0 when not read from a file).
    """

    filename: str
    image_wh_px: tuple[int, int] | None
    names: tuple[str, ...]
    xyxy_px: np.ndarray
    difficult: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    line_no: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        xyxy = np.asarray(self.xyxy_px, dtype=np.float64)
        xyxy = xyxy.reshape(-1, 4) if xyxy.size else np.zeros((0, 4))
        difficult = np.asarray(self.difficult, dtype=bool).reshape(-1)
        if len(difficult) == 0 and len(xyxy):
            difficult = np.zeros(len(xyxy), dtype=bool)
        line_no = np.asarray(self.line_no, dtype=np.int64).reshape(-1)
        if len(line_no) == 0 and len(xyxy):
            line_no = np.zeros(len(xyxy), dtype=np.int64)
        if not (len(self.names) == len(xyxy) == len(difficult) == len(line_no)):
            raise ValueError(f"VocAnnotation: {len(self.names)} names, {len(xyxy)} boxes, {len(difficult)} flags, "
                             f"{len(line_no)} line numbers")
        object.__setattr__(self, "line_no", line_no)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "xyxy_px", xyxy)
        object.__setattr__(self, "difficult", difficult)

    def to_boxes(self, names: Sequence[str], image_wh_px: tuple[int, int] | None = None,
                 path: str | Path = "") -> tuple[ImageBoxes, list[Issue]]:
        """Map class names to ids in ``names``; objects of unknown classes are dropped and reported.

        The kept objects are ``[i for i, n in enumerate(self.names) if n in names]``, in file order.
        """
        size = image_wh_px or self.image_wh_px
        if size is None:
            raise InputError("VOC file has no <size> and the image size is unknown", path=path)
        index = {name: i for i, name in enumerate(names)}
        keep = [i for i, name in enumerate(self.names) if name in index]
        issues = [make_issue("unknown-class", f"class {name!r} is not one of {list(names)}", path, int(line) or None)
                  for name, line in zip(self.names, self.line_no, strict=True) if name not in index]
        cls = np.array([index[self.names[i]] for i in keep], dtype=np.int64)
        return ImageBoxes(self.xyxy_px[keep], cls, size), issues


class _Node:
    """An XML element with the line it starts on (ElementTree does not keep line numbers)."""

    __slots__ = ("tag", "line", "text", "children")

    def __init__(self, tag: str, line: int) -> None:
        self.tag, self.line, self.text, self.children = tag, line, "", []

    def find(self, tag: str) -> _Node | None:
        return next((c for c in self.children if c.tag == tag), None)

    def findall(self, tag: str) -> list[_Node]:
        return [c for c in self.children if c.tag == tag]


def _parse_xml_with_lines(data: bytes) -> _Node:
    parser = expat.ParserCreate()
    stack: list[_Node] = []
    roots: list[_Node] = []

    def start(tag: str, _attrs: dict) -> None:
        node = _Node(tag, parser.CurrentLineNumber)
        (stack[-1].children if stack else roots).append(node)
        stack.append(node)

    def end(_tag: str) -> None:
        stack.pop()

    def chars(text: str) -> None:
        if stack:
            stack[-1].text += text

    parser.StartElementHandler, parser.EndElementHandler, parser.CharacterDataHandler = start, end, chars
    parser.Parse(data, True)
    return roots[0]


def parse_voc_xml(path: str | Path) -> tuple[VocAnnotation | None, list[Issue]]:
    """Read a VOC XML file; objects with a bad box are dropped and reported with their line.

    Returns ``(None, issues)`` when the file cannot be parsed at all (the issue has the parser's line).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        return None, [make_issue("unreadable-label", f"cannot read: {exc.strerror}", path)]
    try:
        root = _parse_xml_with_lines(data)
    except expat.ExpatError as exc:
        return None, [make_issue("bad-xml", f"XML does not parse: {expat.ErrorString(exc.code)}", path, exc.lineno)]
    issues: list[Issue] = []
    if root.tag != "annotation":
        return None, [make_issue("bad-xml", f"root element is <{root.tag}>, expected <annotation>", path, root.line)]
    filename_node = root.find("filename")
    filename = filename_node.text.strip() if filename_node is not None else ""
    size = _voc_size(root, path, issues)
    names: list[str] = []
    boxes: list[list[float]] = []
    difficult: list[bool] = []
    lines: list[int] = []
    for obj in root.findall("object"):
        parsed = _voc_object(obj, size, path, issues)
        if parsed is not None:
            names.append(parsed[0])
            boxes.append(parsed[1])
            difficult.append(parsed[2])
            lines.append(obj.line)
    ann = VocAnnotation(filename, size, tuple(names), np.array(boxes), np.array(difficult, dtype=bool),
                        np.array(lines, dtype=np.int64))
    return ann, issues


def _voc_size(root: _Node, path: Path, issues: list[Issue]) -> tuple[int, int] | None:
    size = root.find("size")
    if size is None:
        return None
    try:
        width = int(float(_child_text(size, "width")))
        height = int(float(_child_text(size, "height")))
    except (TypeError, ValueError):
        issues.append(make_issue("bad-size", "<size> needs numeric <width> and <height>", path, size.line))
        return None
    if width <= 0 or height <= 0:  # LabelImg writes 0×0 when it could not read the image; not an error
        issues.append(make_issue("bad-size", f"<size> is {width}×{height}", path, size.line, WARNING))
        return None
    return width, height


def _child_text(node: _Node, tag: str) -> str | None:
    child = node.find(tag)
    return None if child is None else child.text.strip()


def _voc_object(obj: _Node, size: tuple[int, int] | None, path: Path,
                issues: list[Issue]) -> tuple[str, list[float], bool] | None:
    name = _child_text(obj, "name")
    if not name:
        issues.append(make_issue("missing-field", "<object> without <name>", path, obj.line))
        return None
    box = obj.find("bndbox")
    if box is None:
        issues.append(make_issue("missing-field", f"<object> {name!r} without <bndbox>", path, obj.line))
        return None
    try:
        u1, v1, u2, v2 = (float(_child_text(box, tag)) for tag in ("xmin", "ymin", "xmax", "ymax"))
    except (TypeError, ValueError):
        issues.append(make_issue("not-a-number", "<bndbox> needs numeric xmin, ymin, xmax, ymax", path, box.line))
        return None
    for axis, lo, hi in (("width", u1, u2), ("height", v1, v2)):
        if hi < lo:
            issues.append(make_issue("negative-size", f"negative {axis} {hi - lo:g} (max < min)", path, box.line))
            return None
        if hi == lo:
            issues.append(make_issue("zero-size", f"zero {axis}", path, box.line))
            return None
    if size is not None and (u1 < 0 or v1 < 0 or u2 > size[0] or v2 > size[1]):
        issues.append(make_issue("outside-image",
                                 f"box ({u1:g}, {v1:g}, {u2:g}, {v2:g}) leaves the {size[0]}×{size[1]} image",
                                 path, box.line))
        return None
    flag = _child_text(obj, "difficult")
    return name, [u1, v1, u2, v2], flag == "1"


def read_voc_xml(path: str | Path) -> VocAnnotation:
    """Strict :func:`parse_voc_xml`: raises ``InputError`` (file and line) on the first problem."""
    ann, issues = parse_voc_xml(path)
    raise_first(issues)
    assert ann is not None  # parse_voc_xml returns an error issue whenever it returns None
    return ann


def write_voc_xml(path: str | Path, boxes: ImageBoxes, names: Sequence[str], *, image_path: str | Path,
                  depth: int = 3, atomic: bool = True) -> None:
    """Write a LabelImg-style VOC XML atomically; corners are rounded to integer pixels like LabelImg."""
    image_path = Path(image_path)
    width, height = boxes.image_wh_px
    root = ET.Element("annotation")
    ET.SubElement(root, "folder").text = image_path.parent.name
    ET.SubElement(root, "filename").text = image_path.name
    ET.SubElement(root, "path").text = str(image_path)
    ET.SubElement(ET.SubElement(root, "source"), "database").text = "Unknown"
    size = ET.SubElement(root, "size")
    for tag, value in (("width", width), ("height", height), ("depth", depth)):
        ET.SubElement(size, tag).text = str(value)
    ET.SubElement(root, "segmented").text = "0"
    corners = np.rint(boxes.xyxy_px).astype(np.int64)
    for cls, (u1, v1, u2, v2) in zip(boxes.class_id, corners, strict=True):
        if not 0 <= cls < len(names):
            raise InputError(f"class id {int(cls)} has no name (names: {list(names)})", path=path)
        obj = ET.SubElement(root, "object")
        ET.SubElement(obj, "name").text = names[int(cls)]
        ET.SubElement(obj, "pose").text = "Unspecified"
        touches_border = u1 <= 0 or v1 <= 0 or u2 >= width or v2 >= height
        ET.SubElement(obj, "truncated").text = "1" if touches_border else "0"
        ET.SubElement(obj, "difficult").text = "0"
        bnd = ET.SubElement(obj, "bndbox")
        for tag, value in (("xmin", u1), ("ymin", v1), ("xmax", u2), ("ymax", v2)):
            ET.SubElement(bnd, tag).text = str(int(value))
    ET.indent(root, space="\t")
    with open_for_write(path, "wb", atomic=atomic) as fh:
        ET.ElementTree(root).write(fh, encoding="utf-8", xml_declaration=False)


# -------------------------------------------------------------------------------------------------- points
def parse_points(path: str | Path) -> tuple[np.ndarray, list[Issue]]:
    """Read per-plant points, one ``x,y`` (or ``x y``) line per plant.

    Returns:
        ``uv_px`` shape ``(N, 2)`` float64 in image pixels, and the issues of the lines that were skipped.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        return np.zeros((0, 2)), [make_issue("unreadable-label", f"cannot read: {exc.strerror}", path)]
    except UnicodeDecodeError:
        return np.zeros((0, 2)), [make_issue("unreadable-label", "cannot read: not a text file (binary content)",
                                             path)]
    rows: list[tuple[float, float]] = []
    issues: list[Issue] = []
    for line_no, raw in enumerate(text.splitlines(), start=1):
        fields = raw.replace(",", " ").split()
        if not fields:
            continue
        if len(fields) != 2:
            issues.append(make_issue("field-count", f"expected 2 fields 'x,y', got {len(fields)}", path, line_no))
            continue
        try:
            u, v = float(fields[0]), float(fields[1])
        except ValueError:
            issues.append(make_issue("not-a-number", f"not a point: {raw.strip()!r}", path, line_no))
            continue
        if not (math.isfinite(u) and math.isfinite(v)):
            issues.append(make_issue("not-a-number", f"non-finite point {raw.strip()!r}", path, line_no))
            continue
        rows.append((u, v))
    return np.array(rows, dtype=np.float64).reshape(-1, 2), issues


def read_points(path: str | Path) -> np.ndarray:
    """Strict :func:`parse_points`: ``uv_px`` shape ``(N, 2)``, raising on the first bad line."""
    uv_px, issues = parse_points(path)
    raise_first(issues)
    return uv_px


def write_points(path: str | Path, uv_px: np.ndarray, decimals: int = 1, *, atomic: bool = True) -> None:
    """Write ``uv_px (N, 2)`` as ``x,y`` lines atomically (``atomic=False``: see :func:`open_for_write`)."""
    with open_for_write(path, "w", atomic=atomic, encoding="utf-8") as fh:
        for u, v in np.asarray(uv_px, dtype=np.float64).reshape(-1, 2):
            fh.write(f"{u:.{decimals}f},{v:.{decimals}f}\n")


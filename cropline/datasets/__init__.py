"""Dataset tooling: label formats, 3 × 3 tiling and stitching, leakage-free splits, checks, recipes.

Modules (one concept each):

* :mod:`~cropline.datasets.boxes` — :class:`ImageBoxes` (``xyxy_px (N, 4)``, ``class_id (N,)``, image size) and
  box-format conversions (``xyxy_px_to_xywhn``, ``iou_xyxy``).
* :mod:`~cropline.datasets.formats` — YOLO txt, LabelImg VOC XML, point lists; label paths; the dataset YAML.
* :mod:`~cropline.datasets.images` — image listing/reading with EXIF orientation, truncation detected.
* :mod:`~cropline.datasets.point_boxes` — point labels → boxes (fixed px, fixed mm at a GSD, ExG extent).
* :mod:`~cropline.datasets.tiling` / :mod:`~cropline.datasets.tile_folder` — grid geometry; tiling a folder.
* :mod:`~cropline.datasets.stitch` — tile detections → source image, duplicates and cut boxes merged.
* :mod:`~cropline.datasets.split` — seeded 7:2:1 split grouped by source photo, dataset YAML.
* :mod:`~cropline.datasets.check` / :mod:`~cropline.datasets.stats` — dataset checks; summary table and PNG.
* :mod:`~cropline.datasets.convert` — whole-folder YOLO ↔ VOC and points → boxes.
* :mod:`~cropline.datasets.recipe` — recipes (paper layout, maize_uav) run end to end.

For the detector (stable interface)::

    from cropline.datasets.formats import (read_yolo_labels, write_yolo_labels, label_path_for_image,
                                           load_dataset_yaml, DatasetSpec, YoloLabels)

    read_yolo_labels(path, *, num_classes=None, missing_ok=True) -> YoloLabels
        # YoloLabels(class_id (N,) int64, xywhn (N, 4) float64); unpacks: class_id, xywhn = read_yolo_labels(p)
        # a missing file -> no boxes; a bad line -> InputError with file and line
    write_yolo_labels(path, labels: YoloLabels | (class_id, xywhn)) -> None      # atomic, 6 decimals
    label_path_for_image(img_path) -> Path     # last 'images' folder -> 'labels', suffix -> .txt
    load_dataset_yaml(path) -> DatasetSpec
        # DatasetSpec(root: Path, splits: {'train'|'val'|'test': tuple[Path, ...]}, names: tuple[str, ...],
        #             counts: dict, yaml_path: Path); .nc, .images(split)
"""

"""Target assignment and the YOLOv5 loss against hand-worked cases."""

from __future__ import annotations

import math

import torch

from cropline.engine.assign import assign_targets
from cropline.engine.loss import LossConfig, YoloLoss, bbox_ciou
from cropline.models import build_model


def test_assignment_uses_centre_cell_and_two_nearest_neighbours():
    # One 8x8 level; box centre at cell (x 3.2, y 5.7): neighbours left (x 2) and below (y 6).
    anchors = torch.tensor([[1.0, 1.0], [10.0, 10.0]])  # the second fails the ratio test (10 > 4x)
    target = torch.tensor([[0, 0, 3.2 / 8, 5.7 / 8, 1.5 / 8, 1.0 / 8]])
    (t,) = assign_targets(target, [anchors], [(8, 8)])
    cells = sorted(zip(t.cell_x.tolist(), t.cell_y.tolist(), strict=True))
    assert cells == [(2, 5), (3, 5), (3, 6)]
    assert set(t.anchor.tolist()) == {0}
    # Offsets relative to each cell's corner: x 3.2 → 0.2 (own) / 1.2 (left neighbour); y 5.7 → 0.7 / −0.3.
    own = (t.cell_x == 3) & (t.cell_y == 5)
    assert torch.allclose(t.box[own], torch.tensor([[0.2, 0.7, 1.5, 1.0]]), atol=1e-5)


def test_assignment_at_image_border_has_no_outside_neighbour():
    target = torch.tensor([[0, 0, 0.2 / 8, 0.3 / 8, 1 / 8, 1 / 8]])  # in cell (0, 0), near its top-left
    (t,) = assign_targets(target, [torch.tensor([[1.0, 1.0]])], [(8, 8)])
    assert t.cell_x.tolist() == [0] and t.cell_y.tolist() == [0]


def test_ciou_known_values():
    a = torch.tensor([[5.0, 5.0, 4.0, 4.0]])
    assert torch.allclose(bbox_ciou(a, a), torch.tensor([1.0]), atol=1e-6)
    # Same size, disjoint, centres 8 apart on x: IoU 0, enclosing box 12x4, rho^2 = 64, v = 0.
    b = torch.tensor([[13.0, 5.0, 4.0, 4.0]])
    assert torch.allclose(bbox_ciou(a, b), torch.tensor([-64 / (144 + 16)]), atol=1e-6)


def _logit(v: float) -> float:
    return math.log(v / (1 - v))


def test_loss_is_near_zero_box_term_for_predictions_that_encode_the_targets():
    torch.manual_seed(0)
    model = build_model("yolov5n", num_classes=2, img_size=64).train()
    raw = model(torch.rand(1, 3, 64, 64))
    targets = torch.tensor([[0, 1, 0.5, 0.5, 0.25, 0.3]])
    cfg = LossConfig().scaled(2, 3, 64)
    loss_fn = YoloLoss(model.detect.anchors_px, model.detect.strides, 2, cfg)
    assigned = assign_targets(targets, loss_fn.anchors_cells, [tuple(p.shape[2:4]) for p in raw])[0]
    # Overwrite the assigned P3 predictions with the exact inverse of the decode for their targets.
    p = raw[0].detach().clone()
    for k in range(len(assigned.image)):
        bx, by, bw, bh = assigned.box[k].tolist()
        aw, ah = assigned.anchor_wh[k].tolist()
        enc = [_logit((bx + 0.5) / 2), _logit((by + 0.5) / 2), _logit(math.sqrt(bw / aw) / 2),
               _logit(math.sqrt(bh / ah) / 2)]
        p[assigned.image[k], assigned.anchor[k], assigned.cell_y[k], assigned.cell_x[k], :4] = torch.tensor(enc)
    preds = [p, raw[1].detach(), raw[2].detach()]
    # Keep only the P3 positives so the other levels contribute no box loss.
    only_p3 = YoloLoss(model.detect.anchors_px, model.detect.strides, 2, cfg)
    only_p3.anchors_cells = [only_p3.anchors_cells[0], torch.full((3, 2), 1e6), torch.full((3, 2), 1e6)]
    total, items = only_p3(preds, targets)
    assert items.box < 1e-6
    assert total.item() > 0  # objectness and class terms remain


def test_loss_gains_scale_like_yolov5():
    cfg = LossConfig().scaled(num_classes=1, num_levels=3, img_size=320)
    assert cfg.box_gain == 0.05 and cfg.cls_gain == 0.5 / 80 and cfg.obj_gain == 0.25
    assert LossConfig().box_gain == 0.05  # the original is not mutated

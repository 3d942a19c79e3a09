"""Hand each frame's filtered offset to the hydraulic controller over a :mod:`cropline.control` transport.

Two ways to time it:

* default — the offset is the fitted row extended to the implement (straight rows), so it is valid *now* and goes
  out with ``apply_delay_s = 0``;
* ``delay_compensation`` — the offset is taken where the camera sees the row best, at the view centre ``D`` ahead of
  the implement, and goes out with the paper's Eq. 12 wait ``T_w = D/V − T_s`` (``T_s`` the frame's measured
  processing time) so the controller applies it when the implement reaches that ground. This is right for rows
  that bend or for a tractor that wanders, where extending a straight line would be wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from cropline.control.delay import actuation_delay_s
from cropline.control.protocol import OffsetFlags, OffsetMessage
from cropline.control.transport import Transport
from cropline.offset.pipeline import FrameResult


@dataclass
class HandOff:
    """Callable per frame (``run_offset(send=HandOff(...))``).

    Attributes:
        transport: an open link (``open_transport("udp:127.0.0.1:5005")``).
        speed_mps: forward speed (``None``: unknown; delay compensation then falls back to "now").
        min_confidence: below this the frame goes out flagged ``LOW_CONFIDENCE`` (the controller holds).
        delay_compensation: see the module docstring.
        view_lookahead_mm: ``D``, implement → view-centre distance along the tractor (used with delay compensation).
        implement_xy_tractor_mm: the implement's reference point.
    """

    transport: Transport
    speed_mps: float | None = None
    min_confidence: float = 0.2
    delay_compensation: bool = False
    view_lookahead_mm: float = 0.0
    implement_xy_tractor_mm: tuple[float, float] = (0.0, 0.0)
    seq: int = 0

    def message(self, result: FrameResult) -> OffsetMessage:
        out = result.output
        flags = OffsetFlags(0)
        offset, wait = out.offset_mm, 0.0
        if out.state == "lost" or not math.isfinite(out.offset_mm):
            flags |= OffsetFlags.ROW_LOST
        elif out.state != "tracking" or out.confidence < self.min_confidence:
            flags |= OffsetFlags.LOW_CONFIDENCE
        if self.delay_compensation and math.isfinite(offset) and self.speed_mps:
            # the row's offset at the view centre, D ahead of the implement: d + D·tan(heading)
            offset = offset + self.view_lookahead_mm * math.tan(math.radians(out.heading_deg))
            latency_s = sum(result.latency_ms.values()) / 1000.0
            wait = actuation_delay_s(self.view_lookahead_mm, self.speed_mps, latency_s).wait_s
            wait = min(wait, 65.0)  # the wire's limit; a near-stopped tractor waits for the next frame anyway
        msg = OffsetMessage(offset_mm=offset, heading_deg=out.heading_deg, confidence=float(out.confidence),
                            speed_mps=math.nan if self.speed_mps is None else self.speed_mps,
                            seq=self.seq % 2**32, timestamp_s=max(result.time_s, 0.0), flags=flags,
                            apply_delay_s=wait)
        self.seq += 1
        return msg

    def __call__(self, result: FrameResult) -> None:
        self.transport.send(self.message(result))

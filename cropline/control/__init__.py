"""Control hand-off at run time: from a lateral offset in millimetres to a moving implement.

This package is what runs on the vehicle — the vision computer's side of the link and the controller's
(firmware's) side. The desk simulator that closes the loop around it is :mod:`cropline.sim`; GNSS offsets are
:mod:`cropline.gnss`. Nothing here imports either.

- :mod:`cropline.control.protocol` — the framed binary wire format (version byte, CRC-16/CCITT-FALSE), its
  messages (:class:`~cropline.control.protocol.OffsetMessage` host → controller,
  :class:`~cropline.control.protocol.StatusMessage` controller → host) and a streaming decoder that resynchronises.
- :mod:`cropline.control.transport` — serial (pyserial, with reconnect), UDP and in-memory links;
  :func:`~cropline.control.transport.open_transport` parses ``serial:/dev/ttyUSB0@115200``, ``udp:HOST:PORT``,
  ``memory:``.
- :mod:`cropline.control.delay` — the paper's Eq. 12 (``T_w = D/V − T_s``) and a scheduler that releases each
  offset when the implement reaches the ground the camera saw.
- Controller side (what an MCU author ports): :mod:`cropline.control.pid` and :mod:`cropline.control.nnpid` (PID
  with the paper's gains, a single-neuron adaptive PID), :mod:`cropline.control.valve` (their output → relay or
  proportional valve command), :mod:`cropline.control.setpoint` (the second paper's deadband and
  speed-dependent rate rule), :mod:`cropline.control.watchdog` (valve neutral when something is wrong) and
  :mod:`cropline.control.controller` (the controller's whole loop, what the STM32 runs).

Sign convention (project-wide): positive ``offset_mm`` means the implement is RIGHT of the row and must shift left.
Nothing is imported here, so ``import cropline.control.protocol`` stays cheap.
"""

"""Control hand-off: from a lateral offset in millimetres to a moving implement.

The modules, in the order a frame's offset passes through them:

- :mod:`cropline.control.protocol` — the framed binary wire format (version byte, CRC-16/CCITT-FALSE), its
  messages (:class:`~cropline.control.protocol.OffsetMessage` host → controller,
  :class:`~cropline.control.protocol.StatusMessage` controller → host) and a streaming decoder that resynchronises.
- :mod:`cropline.control.transport` — serial (pyserial, with reconnect), UDP and in-memory links;
  :func:`~cropline.control.transport.open_transport` parses ``serial:/dev/ttyUSB0@115200``, ``udp:HOST:PORT``,
  ``memory:``.
- :mod:`cropline.control.delay` — the paper's Eq. 12 (``T_w = D/V − T_s``) and a scheduler that releases each
  offset when the implement reaches the ground the camera saw; :mod:`cropline.control.tracker` — the row line
  extended back to the implement, Kalman-filtered and predicted to when the command acts.
- :mod:`cropline.control.pid`, :mod:`cropline.control.nnpid` — PID with the paper's gains and a single-neuron
  adaptive PID; :mod:`cropline.control.valve` maps their output to a relay or a proportional valve;
  :mod:`cropline.control.setpoint` holds the second paper's deadband and speed-dependent rate rule;
  :mod:`cropline.control.watchdog` puts the valve in neutral when something is wrong;
  :mod:`cropline.control.controller` is the controller's whole loop (what the STM32 runs).
- :mod:`cropline.control.plant` — the relay valve + double-acting cylinder and the proportional valve + four-bar
  hitch; :mod:`cropline.control.field` (tractor wander, perception model) and :mod:`cropline.control.sim` close
  the loop on a desk, :mod:`cropline.control.faults` injects and checks faults, :mod:`cropline.control.steptest`
  is the second paper's controller test; :mod:`cropline.control.metrics` scores the runs as the papers do and
  :mod:`cropline.control.report` / :mod:`cropline.control.plots` print and draw them.
- :mod:`cropline.control.gnss` — NMEA GGA/RMC/VTG, an A-B line, cross-track error;
  :mod:`cropline.control.fusion` blends it with the vision offset.

Sign convention (project-wide): positive ``offset_mm`` means the implement is RIGHT of the row and must shift left.
Nothing is imported here, so ``import cropline.control.protocol`` stays cheap.
"""

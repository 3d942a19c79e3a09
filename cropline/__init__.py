"""cropline: keep a tractor implement on its crop row.

Data flows one way: frames → detector → plant points → ground plane → rows → offset/filter →
hand-off → controller. Each stage is a module with a plain-data interface; the CLI composes them.
"""

import os

__version__ = "0.1.0"

# OpenMP threads that spin while idle fight other processes on a small CPU: measured on a busy 2-core machine, a
# 2-thread torch forward pass took a median 2,859 ms spinning vs 103 ms with passive waiting (docs/performance.md).
# Only a default: set OMP_WAIT_POLICY yourself to override it; it applies if torch is imported after cropline.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

"""cropline: keep a tractor implement on its crop row.

Data flows one way: frames → detector → plant points → ground plane → rows → offset/filter →
hand-off → controller. Each stage is a module with a plain-data interface; the CLI composes them.
"""

__version__ = "0.1.0"

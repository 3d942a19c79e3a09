"""Per-thread scratch arrays reused from frame to frame (issue 15: no large allocations per frame).

A frame's large temporaries (the vegetation index, the component labels, the index's integral image, the mask's
distance transform: several megabytes at 640×480) were allocated afresh for every frame. The C allocator
hands such blocks back to the kernel when they are freed and maps them again for the next frame, and every
first write to a fresh page is a page fault: about 900 per frame, a millisecond or more on a busy machine.
:func:`work_buffer` keeps one array per name, shape and dtype per thread instead. Only for arrays that never
leave the function that fills them (the next frame overwrites them); each thread has its own.
"""

from __future__ import annotations

import threading

import numpy as np

_LOCAL = threading.local()
#: Arrays kept per thread at most (a few names × the frame sizes in use); beyond that the cache starts afresh.
_MAX_BUFFERS = 16


def work_buffer(name: str, shape: tuple[int, ...], dtype: type | np.dtype) -> np.ndarray:
    """An uninitialised C-contiguous array of ``shape`` and ``dtype``, the same one for every call from this
    thread with the same arguments: its contents are garbage and are overwritten by the next such call."""
    cache = getattr(_LOCAL, "buffers", None)
    if cache is None:
        cache = _LOCAL.buffers = {}
    key = (name, tuple(int(s) for s in shape), np.dtype(dtype).str)
    buf = cache.get(key)
    if buf is None:
        if len(cache) >= _MAX_BUFFERS:
            cache.clear()
        buf = cache[key] = np.empty(key[1], dtype=dtype)
    return buf

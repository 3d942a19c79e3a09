"""Suite-wide fixtures."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    """Run each test with one torch thread, restoring the setting afterwards.

    The tests run tiny convolutions. On a 2-core machine that is also running other processes, two OpenMP
    threads wait on each other and the same forward pass was measured 5-40x slower than with one thread.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)

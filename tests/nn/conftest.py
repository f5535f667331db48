import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    """These tests run many small ops; on a shared 2-core machine two intra-op threads contend
    badly (measured 50x slower under load), so they run single-threaded; restored afterwards."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)

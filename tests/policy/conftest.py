"""One torch thread in the policy tests: on a CPU shared with other jobs, intra-op threads
spin-wait and make tiny training runs many times slower."""

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)

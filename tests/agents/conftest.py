"""One torch thread for the agent tests: on a shared 2-core machine two OpenMP threads contend
with other processes and run tiny networks many times slower."""

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)

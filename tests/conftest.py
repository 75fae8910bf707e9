"""Fixtures shared by every test folder: a memory limit for the hostile-file tests."""

import contextlib
import gc
import resource

import pytest


def address_space() -> int:
    """This process's virtual memory size in bytes (what ``RLIMIT_AS`` limits)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize in /proc/self/status")


@pytest.fixture
def memory_limit():
    """``with memory_limit(mb):`` runs its block with this process's address space limited to
    ``mb`` MB above what it uses now, so a reader that expands a bomb fails with a
    ``MemoryError`` instead of taking the machine (the limit is lifted afterwards)."""
    original = resource.getrlimit(resource.RLIMIT_AS)

    @contextlib.contextmanager
    def limited(mb: int = 300):
        before = resource.getrlimit(resource.RLIMIT_AS)  # blocks nest: each restores its own
        gc.collect()
        limit = address_space() + (mb << 20)
        for bound in before:
            if bound != resource.RLIM_INFINITY:
                limit = min(limit, bound)
        resource.setrlimit(resource.RLIMIT_AS, (limit, before[1]))
        try:
            yield
        finally:
            resource.setrlimit(resource.RLIMIT_AS, before)

    yield limited
    resource.setrlimit(resource.RLIMIT_AS, original)

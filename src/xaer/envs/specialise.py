"""Calling a compiled kernel without numba's per-call typing of its arguments.

numba's dispatcher works out the type of every argument at every call; for a named tuple of
arrays it does so element by element in Python (about 1.5 µs for seven arrays here), which
would make the environments' records of arrays cost more than the arrays passed one by one.
:func:`specialised` compiles (or loads from numba's cache) the kernel once for the types of
example arguments and returns that compiled specialisation itself, which unboxes its arguments
without typing them: a named tuple then costs less than the loose arrays did.

The caller must keep passing arguments of exactly those types. The environments do: their
records hold arrays allocated once (a loaded state is written into them in place), and their
scalars are always of one type.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba as nb


def specialised(kernel: Any, *example_args: Any) -> Callable[..., Any]:
    """numba ``kernel`` compiled for the types of ``example_args``, called without typing."""
    return kernel.compile(tuple(nb.typeof(arg) for arg in example_args))

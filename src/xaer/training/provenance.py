"""What made a run: the code (xaer's version and git commit), the numerical libraries, the
CPU and how torch ran on it. Recorded in every run's ``status.json``, one entry per stretch
of training (a resumed run may continue on another machine), since a run re-trained
reproduces bit for bit only on the same CPU type with the same versions. Also the CPU's
instruction-set levels and whether it runs bf16 natively (``cpu_isa``, ``native_bf16``), which
``xaer bench train`` prints.
"""

from __future__ import annotations

import functools
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

# The CPU's vector extensions that decide which kernels torch and numba run (Linux flag names).
VECTOR_FLAGS = ("avx2", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16")
# The instruction-set levels ``cpu_isa`` names, in order, each with the Linux flags that show it.
ISA_LEVELS = (("AVX2", ("avx2",)), ("AVX-512", ("avx512f",)), ("AVX512_BF16", ("avx512_bf16",)),
              ("AMX", ("amx_bf16", "amx_tile")))
# The flags of the units that run bfloat16 products natively; without them torch emulates bf16.
BF16_FLAGS = ("avx512_bf16", "amx_bf16")


@functools.cache
def _machine() -> dict[str, Any]:
    """The parts that do not change while this process lives."""
    import numba
    import numpy
    import torch

    model, flags = _cpuinfo()
    commit, dirty = _git_state(Path(__file__).resolve().parent)
    return {
        "xaer": _version(),
        "git_commit": commit,
        "git_dirty": dirty,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
        "numba": numba.__version__,
        "cpu": model,
        "cpu_flags": [f for f in VECTOR_FLAGS if f in flags],
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }


def provenance(precision: str, device: str) -> dict[str, Any]:
    """This process's provenance for a run in ``precision`` on ``device``, with torch's
    current thread count."""
    import torch

    return {**_machine(), "torch_threads": torch.get_num_threads(), "precision": precision,
            "device": device}


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux, else what ``platform`` says)."""
    return _cpuinfo()[0]


def cpu_isa() -> tuple[str, ...]:
    """The x86 instruction-set levels this CPU has, in order, from ``ISA_LEVELS`` ("AVX2",
    "AVX-512", "AVX512_BF16", "AMX"): what decides torch's kernels and their speed. Empty
    where the flags are unknown (not Linux) or the CPU is not x86."""
    flags = _cpuinfo()[1]
    return tuple(name for name, shown_by in ISA_LEVELS if flags & set(shown_by))


def native_bf16() -> bool:
    """Whether this CPU runs bfloat16 products in hardware (AMX-BF16 or AVX512_BF16). Without
    them torch emulates bf16, and ``precision="bf16"`` runs many times slower than fp32."""
    return bool(_cpuinfo()[1] & set(BF16_FLAGS))


def differs(a: dict[str, Any], b: dict[str, Any]) -> list[str]:
    """The fields of two provenance entries that differ, ``from_step``, ``changed`` and
    ``settings`` (a resume's changed run settings) aside."""
    keys = (set(a) | set(b)) - {"from_step", "changed", "settings"}
    return sorted(k for k in keys if a.get(k) != b.get(k))


def _version() -> str | None:
    try:
        return metadata.version("xaer")
    except metadata.PackageNotFoundError:
        return None


@functools.cache
def _cpuinfo() -> tuple[str, frozenset[str]]:
    """The CPU model and flags from /proc/cpuinfo (Linux), else what ``platform`` says; read
    once per process."""
    text = _cpuinfo_text()
    if text is None:
        return platform.processor() or platform.machine(), frozenset()
    return _parse_cpuinfo(text)


def _cpuinfo_text() -> str | None:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return None


def _parse_cpuinfo(text: str) -> tuple[str, frozenset[str]]:
    """The first processor's model name and x86 flags in a /proc/cpuinfo ``text`` (the machine
    type for a model where there is none)."""
    model, flags = "", frozenset[str]()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and not model:
            model = value.strip()
        elif key == "flags" and not flags:
            flags = frozenset(value.split())
    return model or platform.machine(), flags


def _git_state(where: Path) -> tuple[str | None, bool | None]:
    """The commit of the git checkout holding xaer's source and whether its tracked files
    differ from it (None, None for an installed wheel or without git)."""
    try:
        commit = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"],
                                capture_output=True, text=True, timeout=10, check=True)
        status = subprocess.run(["git", "-C", str(where), "status", "--porcelain",
                                 "--untracked-files=no"], capture_output=True, text=True,
                                timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return None, None
    return commit.stdout.strip() or None, bool(status.stdout.strip())

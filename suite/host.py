"""The machine a run computed on, recorded in its summary: float sums run in an order that
depends on the vector width (torch's kernels, the PETS kernel's ``LANES``), so one key can give
numbers that differ in the last digits on another instruction set (docs/RESULTS.md measures by how much)."""

import functools
import os
from pathlib import Path
import platform

__all__ = ["ISA_LIMITS", "host_facts", "widest_isa"]

#: the vector instruction sets, widest first, as /proc/cpuinfo names the flag that marks each
_ISAS = (("avx512f", "avx512"), ("avx2", "avx2"), ("avx", "avx"), ("sse4_2", "sse4.2"))


@functools.cache
def _cpuinfo() -> tuple[str, set[str]]:
    """(CPU model name, its flags) from /proc/cpuinfo; the platform's words elsewhere."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or platform.machine(), set()
    field = lambda name: next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith(name)), "")  # noqa: E731
    return field("model name") or platform.machine(), set(field("flags").split())


def widest_isa() -> str:
    """The widest vector instruction set the CPU has (``avx512``, ``avx2``, ...; the machine's name elsewhere)."""
    flags = _cpuinfo()[1]
    return next((name for flag, name in _ISAS if flag in flags), platform.machine())


#: the variables that hold a library below the CPU's widest ISA: torch's own kernels, oneDNN
#: (torch's convolutions), MKL (torch's BLAS), OpenBLAS (numpy's BLAS)
ISA_LIMITS = ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "MKL_ENABLE_INSTRUCTIONS", "OPENBLAS_CORETYPE")


def host_facts(threads: int) -> dict:
    """What a run's numbers may depend on beyond its key: the CPU, the widest vector ISA it
    has and the one torch's kernels dispatch to, the variables of :data:`ISA_LIMITS` that hold
    a library lower (lower-cased names, "" when unset), the torch and numpy versions, the threads."""
    import numpy as np
    import torch
    return {"cpu": _cpuinfo()[0], "isa": widest_isa(), "torch_isa": torch.backends.cpu.get_cpu_capability().lower(),
            **{name.lower(): os.environ.get(name, "") for name in ISA_LIMITS}, "torch": torch.__version__,
            "numpy": np.__version__, "threads": threads}

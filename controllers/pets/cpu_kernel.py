"""The planner's reward on CPU as one compiled kernel (``cpu_kernel.cpp``).

oneDNN runs the ensemble's grouped 3 × 3 convolutions of 8 maps with most of its vector
lanes idle. The kernel lays 16 candidate action sequences along each pixel instead (one
vector with AVX-512, two with AVX2, four with SSE: ``LANES`` in the source), and runs every member and horizon step of a block of them in one pass, through to the reward
(docs/PERFORMANCE.md). It is built once per network shape (hidden maps, linear skip,
predicted change) and machine with the C++ compiler (``$CXX``, ``g++`` or ``c++``;
``-O3 -march=native -ffp-contract=off``: the one fused multiply-add is explicit, so every
vector width gives the same bits) into ``cache_dir()/kernels``, loaded with ctypes (which releases
the GIL), and called on ``torch.get_num_threads()`` ranges of blocks at once. The rewards
equal the torch path's up to float rounding (the sums run in another order; the tests
check both the rewards and the plans).
"""

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

from .grid import ActuatorGrid
from .model import STATE_CHANNELS, ProbabilisticEnsemble

__all__ = ["KernelReward", "KernelUnavailable", "compiler", "kernel_path", "library"]

SOURCE = Path(__file__).with_name("cpu_kernel.cpp")
BLOCK = 16  # candidates per vector (NB in the source)
HORIZONS = (1, 2)


class KernelUnavailable(RuntimeError):
    """No C++ compiler, or the kernel did not build."""


def compiler() -> str | None:
    """The C++ compiler to use: ``$CXX``, else ``g++``, else ``c++``; None when none is on the PATH."""
    for name in (os.environ.get("CXX"), "g++", "c++"):
        if name and (path := shutil.which(name)):
            return path
    return None


def _machine() -> str:
    """What ``-march=native`` depends on: the CPU's flags (Linux) or its name."""
    try:
        return next(line for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("flags"))
    except (OSError, StopIteration):
        import platform
        return platform.processor() or platform.machine()


def _flags(hidden: int, skip: bool, change: bool, lanes: int | None = None) -> list[str]:
    """The compiler's flags; ``lanes`` (4, 8 or 16 floats a vector) forces a vector width,
    else the machine's widest (the tests build every width on one machine)."""
    return ["-O3", "-march=native", "-ffp-contract=off", "-std=c++17", "-shared", "-fPIC",
            f"-DHIDDEN={hidden}", f"-DSKIP={int(skip)}", f"-DCHANGE={int(change)}",
            *([f"-DLANES={lanes}"] if lanes else [])]


def kernel_path(cxx: str, hidden: int, skip: bool, change: bool, lanes: int | None = None) -> Path:
    """Where the kernel of one network shape, compiler and machine lives (``<cache>/kernels``)."""
    from suite.calibration import cache_dir
    key = hashlib.sha256("\0".join([SOURCE.read_text(), cxx, *_flags(hidden, skip, change, lanes),
                                    _machine()]).encode())
    return cache_dir() / "kernels" / f"pets_reward_{key.hexdigest()[:16]}.so"


def _private_folder(folder: Path) -> None:
    """Create ``folder`` with mode 0700; refuse one that someone else could write to."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = folder.stat()
    if st.st_uid != os.getuid() or st.st_mode & 0o022:
        raise KernelUnavailable(f"the PETS CPU kernel's folder {folder} is writable by others or not yours; "
                                "refusing to load code from it (chmod 700 it, or remove it)")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@functools.cache
def library(hidden: int, skip: bool, change: bool, lanes: int | None = None) -> ctypes.CDLL:
    """The kernel for one network shape (and vector width: :func:`_flags`), built on first use;
    :class:`KernelUnavailable` when it cannot be.

    It is loaded only if it is the file this suite built: its SHA-256, recorded beside it
    (``.so.sha256``) when it was built in a private (0700) folder, must match."""
    cxx = compiler()
    if cxx is None:
        raise KernelUnavailable("the PETS CPU kernel needs a C++ compiler (g++, c++ or $CXX) and none is on the PATH")
    path = kernel_path(cxx, hidden, skip, change, lanes)
    digest = path.with_name(path.name + ".sha256")
    try:
        _private_folder(path.parent)
        if not path.exists():
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            done = subprocess.run([cxx, *_flags(hidden, skip, change, lanes), str(SOURCE), "-o", str(tmp)],
                                  capture_output=True, text=True)
            if done.returncode:
                raise KernelUnavailable(f"the PETS CPU kernel did not build ({cxx}): {done.stderr.strip()[-2000:]}")
            digest_tmp = digest.with_suffix(f".{os.getpid()}.tmp")
            digest_tmp.write_text(_sha256(tmp))
            os.replace(digest_tmp, digest)
            os.replace(tmp, path)
    except OSError as e:
        raise KernelUnavailable(f"the PETS CPU kernel could not be built into {path.parent}: {e}") from e
    if not digest.is_file() or digest.read_text().strip() != _sha256(path):
        raise KernelUnavailable(f"refusing to load {path}: it is not the kernel this suite built (its SHA-256 "
                                "differs from the one recorded at build time); delete it to rebuild")
    lib = ctypes.CDLL(str(path))
    p, i = ctypes.c_void_p, ctypes.c_int
    lib.pets_reward.argtypes = [p, i, i, i, i, i, i, *[p] * 10, ctypes.c_float, p]
    lib.pets_reward.restype = None
    return lib


@functools.cache
def _pool(threads: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(threads, thread_name_prefix="pets-kernel")


class KernelReward:
    """``plan``'s reward function through the kernel: normalised actions (B, P, T, n_act) →
    rewards (B, P), each candidate through every member (``averaged``) with r̂ = μ
    (``propagation = mean``), reward −Σ_h ‖r̂_{t+h}‖² on the actuators.

    ``shared[k]`` (B, 1, E·width, H, W) is the first layer's pre-activation of the state's
    channels at step k, bias included (as ``plan`` computes it); ``ratio`` the action scale
    over the command scale (the step-2 command is v_{t−1} + a_t·ratio)."""

    def __init__(self, model: ProbabilisticEnsemble, grid: ActuatorGrid, state: torch.Tensor,
                 shared: list[torch.Tensor], ratio: float, horizon: int):
        e, width, hidden = model.members, model.width, model.hidden
        self.lib = library(*model.shape)
        self.members, self.horizon, self.side, self.slope = e, horizon, grid.n_side, model.slope
        n = grid.n_side
        self.pad_index = (grid.index // n + 1) * (n + 2) + grid.index % n + 1
        f32 = lambda t: t.detach().to(torch.float32).contiguous()
        w1 = model.conv1.weight.view(e, width, model.in_channels, 3, 3)
        per_input = lambda w: w.permute(0, 2, 3, 4, 1)  # (E, width|out, C, 3, 3) → (E, C, 3, 3, out)
        self.w_step1 = f32(per_input(w1[:, :, STATE_CHANNELS:]))
        self.w_step2 = f32(per_input(torch.stack([w1[:, :, 0] * ratio + w1[:, :, 1], w1[:, :, 4], w1[:, :, 8]], 2)))
        self.w2 = f32(per_input(model.conv2.weight.view(e, hidden, hidden, 3, 3)))
        self.b2 = f32(model.conv2.bias)
        self.w3 = f32(model.out.weight.view(e, 2, hidden, 3, 3)[:, 0])
        self.b3 = f32(model.out.bias.view(e, 2)[:, 0])
        self.shared = [[f32(s[b, 0]) for s in shared] for b in range(state.shape[0])]
        self.r_t = [f32(state[b, 4]) for b in range(state.shape[0])]
        self.mask = f32(grid.mask)

    def _images(self, actions: torch.Tensor) -> torch.Tensor:
        """(P, T, n_act) → (blocks, T, (H+2)·(W+2), 16) with zeros off the actuators and past P."""
        p, t, n_act = actions.shape
        blocks = -(-p // BLOCK)
        padded = actions.new_zeros(blocks * BLOCK, t, n_act)
        padded[:p] = actions
        img = actions.new_zeros(blocks, t, (self.side + 2) ** 2, BLOCK)
        img.index_copy_(2, self.pad_index, padded.view(blocks, BLOCK, t, n_act).permute(0, 2, 3, 1))
        if img.data_ptr() % (4 * BLOCK):  # the kernel loads whole vectors (torch allocates on 64 bytes)
            raise RuntimeError("the PETS CPU kernel needs its action images aligned on 64 bytes")
        return img

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        b, p = actions.shape[:2]
        out = torch.empty(b, -(-p // BLOCK) * BLOCK, dtype=torch.float32)
        for loop in range(b):
            img = self._images(actions[loop].to(torch.float32))
            args = [self.shared[loop][0], self.shared[loop][-1], self.w_step1, self.w_step2, self.w2, self.b2,
                    self.w3, self.b3, self.r_t[loop], self.mask]
            blocks, threads = img.shape[0], max(1, min(torch.get_num_threads(), img.shape[0]))
            cuts = [blocks * i // threads for i in range(threads + 1)]
            call = lambda lo, hi: self.lib.pets_reward(
                img.data_ptr(), lo, hi, self.horizon, self.members, self.side, self.side,
                *[a.data_ptr() for a in args], self.slope, out[loop].data_ptr())
            list(_pool(threads).map(call, cuts[:-1], cuts[1:]))
        return out[:, :p].to(actions.dtype)

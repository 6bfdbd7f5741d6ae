"""``make gpu-check``: the checks that need a GPU, in one call of a lent device machine.

The parts run one after another, each in its own process with a time limit, so one that
fails or runs long costs only itself:
- ``tests``: ``tests/test_cuda.py`` (the same code on CUDA as on the CPU);
- ``plant``: ``make bench``'s plant rows, CPU and CUDA in the same run;
- ``controllers``: ``make bench``'s act() latency rows (integrator, LQG, EOF, PO4AO), CPU and CUDA;
- ``pets``: ``make bench-pets``'s CUDA rows (its CPU rows take minutes at paper size; they are
  in ``docs/PERFORMANCE.md``).
Each part's output goes to ``<out>/<part>.log``; ``<out>/summary.md`` lists each part's
status and wall time. The device machine has its own Python and torch and no network, so
nothing is installed: run it with that Python from the repository root
(``PYTHONPATH=. python3 -m suite.tools.gpu_check --out $OUT``, which is what ``make
gpu-check GPU_PY=python3 GPU_OUT=$OUT`` does).
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

from ..errors import AobenchError
from ..run_folder import check_folder
from .bench import host

__all__ = ["PARTS", "main"]

#: part → (command after ``python -m``, time limit in s); the limits add to 9 min, under one call's 10
PARTS = {
    "tests": (["pytest", "-q", "-p", "no:cacheprovider", "tests/test_cuda.py"], 120),
    "plant": (["suite.tools.bench", "--only", "plant"], 150),
    "controllers": (["suite.tools.bench", "--only", "controllers"], 180),
    "pets": (["suite.tools.bench_pets", "--devices", "cuda"], 90),
}


def _run_part(name: str, out: Path) -> tuple[str, float]:
    argv, limit = PARTS[name]
    log = out / f"{name}.log"
    t0 = time.perf_counter()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(log, "w") as f:
        try:
            rc = subprocess.run([sys.executable, "-m", *argv], stdout=f, stderr=subprocess.STDOUT,
                                timeout=limit, env=env).returncode
            status = "passed" if rc == 0 else f"failed (exit {rc})"
        except subprocess.TimeoutExpired:
            status = f"stopped at its {limit} s limit"
    return status, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/gpu-check", help="folder for the logs and summary.md")
    ap.add_argument("--only", nargs="+", choices=list(PARTS), help="these parts (default: all, in order)")
    ap.add_argument("--allow-cpu", action="store_true",
                    help="run without CUDA (to check this tool; the CUDA rows and tests are then absent)")
    a = ap.parse_args(argv)
    if not (torch.cuda.is_available() or a.allow_cpu):
        print("error: gpu-check: no CUDA device here (torch.cuda.is_available() is False); "
              "run it on a GPU machine, or give --allow-cpu to check the tool", file=sys.stderr)
        return 2
    try:
        out = check_folder(a.out, "--out", "the logs and summary.md are written there")
    except AobenchError as e:
        print(f"error: gpu-check: {e}", file=sys.stderr)
        return 2
    lines = ["# gpu-check", "", f"host: {host()}; torch {torch.__version__}", "",
             "| part | status | wall s | log |", "| --- | --- | --- | --- |"]
    failed = False
    for name in a.only or PARTS:
        status, seconds = _run_part(name, out)
        failed |= status != "passed"
        lines.append(f"| {name} | {status} | {seconds:.0f} | {name}.log |")
        print(lines[-1], flush=True)
        (out / "summary.md").write_text("\n".join(lines) + "\n")  # after each part: a stopped call keeps the rest
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""The same run keys computed on two instruction sets: how far one key's numbers move with the host.

A run's key holds its threads, not its CPU; torch's kernels sum in an order that depends on
the vector width they dispatch to. This computes each run twice on this machine: once as
the store has it (the machine's widest ISA), once in a child process with
``ATEN_CPU_CAPABILITY``, ``ONEDNN_MAX_CPU_ISA`` and ``MKL_ENABLE_INSTRUCTIONS`` holding torch's
kernels, its convolutions and its BLAS to that ISA (:func:`limits`), its own store and cache (so its
calibration and tuning are its own too, as on another host) and no archive. It writes
``results/tables/<profile>/isa_spread.csv``: per run both Strehl values, their difference,
whether the per-frame residuals are the same bits (and their largest relative difference),
stability, and the host facts of each (``suite/host.py``); ``docs/RESULTS.md`` shows it
beside the seed-to-seed spread.

The PETS CPU kernel is compiled for the machine (``-march=native``) and gives the same bits at
every vector width (``tests/test_pets_kernel.py``), so a PETS row measures torch's part.

Usage: ``python -m suite.tools.isa_spread --scenarios mag0 mag10 --controllers integrator lqg
[--profile ci] [--seeds 0] [--isa avx2]``.
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np

from suite.errors import AobenchError
from suite.report.tables import csv_text, first_loop, read_table
from suite.store import RunSpec, RunStore

__all__ = ["isa_spread", "limits", "main"]

FIELDS = ("strehl_h", "stable")


def limits(isa: str) -> dict[str, str]:
    """The variables (:data:`suite.host.ISA_LIMITS`) that hold torch's kernels, oneDNN and MKL to
    ``isa`` (``avx2``; OpenBLAS, numpy's, keeps its own setting: this workplace holds it at
    Haswell, i.e. AVX2, on every host)."""
    return {"ATEN_CPU_CAPABILITY": isa, "ONEDNN_MAX_CPU_ISA": isa.upper(), "MKL_ENABLE_INSTRUCTIONS": isa.upper()}


def _other_isa_run(spec: RunSpec, isa: str, folder: Path) -> dict:
    """The summary of ``spec`` computed in a child process with torch held to ``isa``."""
    env = {**os.environ, **limits(isa), "AOBENCH_ARCHIVE": "", "AOBENCH_CACHE": str(folder / "cache"),
           "AOBENCH_STORE": str(folder / "store")}
    cmd = [sys.executable, "-m", "suite", "run", spec.scenario, spec.controller, "--profile", spec.profile,
           "--seed", str(spec.seed), "--json"]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if out.returncode:
        raise AobenchError(f"{spec.label()} with ATEN_CPU_CAPABILITY={isa}: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout)


def isa_spread(specs: list[RunSpec], isa: str, folder: Path, store: RunStore) -> list[dict]:
    """Rows: each spec on this machine's ISA (through ``store``) and on ``isa`` (under ``folder``)."""
    rows = []
    for spec in specs:
        run = store.get(spec, progress=False)
        native = run.summary
        other = _other_isa_run(spec, isa, folder)
        with np.load(Path(other["run_folder"]) / "frames.npz") as z:
            a_rms, b_rms = run.frames["residual_rms_m"], z["residual_rms_m"]
        if other["key"] != native["key"]:
            raise AobenchError(f"{spec.label()}: the child's key {other['key']} is not {native['key']}")
        a, b = first_loop(native["strehl_h"]), first_loop(other["strehl_h"])
        host_a, host_b = native.get("host", {}), other.get("host", {})
        rows.append({"scenario": spec.scenario, "controller": spec.controller, "seed": spec.seed, "key": spec.key(),
                     "torch_isa_a": host_a.get("torch_isa"), "strehl_a": round(a, 6),
                     "torch_isa_b": host_b.get("torch_isa"), "strehl_b": round(b, 6), "delta": round(b - a, 6),
                     "residual_bits_equal": bool(np.array_equal(a_rms, b_rms)),
                     "residual_max_relative": float(f"{np.max(np.abs(b_rms - a_rms) / np.abs(a_rms)):.3g}"),
                     "stable_a": bool(first_loop(native["stable"])), "stable_b": bool(first_loop(other["stable"])),
                     "cpu": host_a.get("cpu"), "code_version": native["code_version"]})
        print(f"{spec.label()}: {rows[-1]['torch_isa_a']} {a:.6f}, {rows[-1]['torch_isa_b']} {b:.6f}, "
              f"difference {b - a:+.2e}; per-frame residual bits equal: {rows[-1]['residual_bits_equal']}", flush=True)
    return rows


def main(argv=None):
    from suite.sweep import parse_seeds
    p = argparse.ArgumentParser(prog="python -m suite.tools.isa_spread", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenarios", nargs="+", default=["mag0", "mag10"])
    p.add_argument("--controllers", nargs="+", required=True)
    p.add_argument("--profile", default="ci")
    p.add_argument("--seeds", default="0", help="0-2 or 0,3 (default 0)")
    p.add_argument("--isa", default="avx2", help="the ISA torch is held to in the second run (default avx2)")
    p.add_argument("--work", type=Path, default=Path("results/isa-spread"), help="the second runs' store and cache")
    a = p.parse_args(argv)
    try:
        specs = [RunSpec(s, c, a.profile, seed) for s in a.scenarios for c in a.controllers for seed in parse_seeds(a.seeds)]
        for sp in specs:
            sp.config()
        rows = isa_spread(specs, a.isa, a.work / a.isa, RunStore())
    except AobenchError as e:
        raise SystemExit(f"error: {e}") from None
    out = Path("results/tables") / a.profile / "isa_spread.csv"
    old = read_table(out) if out.is_file() and out.stat().st_size else []
    done = {(r["scenario"], r["controller"], r["seed"]) for r in rows}
    merged = sorted([*[r for r in old if (r["scenario"], r["controller"], r["seed"]) not in done], *rows],
                    key=lambda r: (r["scenario"], r["controller"], r["seed"]))
    out.write_text(csv_text(merged))
    print(f"wrote {out} ({len(merged)} rows)")


if __name__ == "__main__":
    main()

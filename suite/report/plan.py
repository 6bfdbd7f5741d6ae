"""Which runs the tables and each figure need, per profile (seed 0 draws the curves and maps)."""

import dataclasses
import sys

from ..store import RunSpec, RunStore, row_name
from ..sweep import sweep

__all__ = ["MAGNITUDES", "MISREGISTERED", "FIGURES", "GPU_RUNS", "VARIANTS", "table_specs", "regress_specs", "figure_specs",
           "seeds_for", "available", "stand_in", "ensure", "not_run_rows", "stand_in_rows"]

MAGNITUDES = {"mag0": 0, "mag9": 9, "mag10": 10}
MISREGISTERED = {"mag0-mr14": 14, "mag0-mr28": 28}
SCENARIOS = (*MAGNITUDES, *MISREGISTERED)
CONTROLLERS = ("integrator", "lqg", "eof", "pets", "po4ao", "theoretical")

#: seeds per profile; PETS costs ~8 min a run at ci on one core (3 seeds in all five
#: scenarios: ~2 h of core time, two runs sharing the 2 cores; the tables' longest part)
_SEEDS = {"ci": range(3), "quick": range(3), "paper": range(5)}
_PETS_SEEDS = {"ci": range(3), "quick": range(1), "paper": range(3)}
#: what CI's `make regress` re-runs (and `make update-reference` records): the ci tables cut
#: to fit CI's 30 minutes on 2 cores next to the tests: seeds 0–1 (PETS: seed 0, ~8 min), the
#: learners (PO4AO ~3 min a run) at mag0 only
REGRESS_SEEDS = range(2)
REGRESS_LEARNER_SEEDS = {"pets": range(1)}
REGRESS_LEARNER_SCENARIOS = {"pets": ("mag0",), "po4ao": ("mag0",)}
#: table rows beyond the controllers' defaults, per profile: (controller, settings), each on
#: the controller's seeds in every scenario, named by :func:`row_name`. PETS with the paper's
#: §5 linear alternative ("a much simpler linear model, e.g., an autoregressive model")
#: separates the planner from the network (issue 22); 15 more PETS runs
VARIANTS = {"ci": (("pets", {"model": "linear"}),)}
#: controllers whose runs at a profile need a GPU: PETS at paper size plans 1.1–4.6 s a step on
#: 2 CPU cores (docs/PERFORMANCE.md), 6–21 h for its 16 000 frames and 20 retrainings
GPU_RUNS = {"paper": ("pets",)}
NEEDS_GPU, NOT_RUN_YET = "needs a GPU", "not run yet (--stored-only)"

#: figure → (scenarios, controllers); every figure draws whatever of these has a run
FIGURES = {
    "fig2": (tuple(MAGNITUDES), CONTROLLERS),
    "fig3": (("mag0",), CONTROLLERS),
    "fig4": (tuple(MAGNITUDES), CONTROLLERS),
    "fig5": (tuple(MAGNITUDES), CONTROLLERS),
    "fig6": (("mag0", *MISREGISTERED), CONTROLLERS),
    "fig7": (("mag0", *MISREGISTERED), CONTROLLERS),
}


def seeds_for(controller: str, profile: str) -> range:
    return (_PETS_SEEDS if controller == "pets" else _SEEDS)[profile]


def table_specs(profile: str) -> list[RunSpec]:
    """Every run of the result tables: scenario × controller (and :data:`VARIANTS`) × its seeds."""
    rows = [(c, {}) for c in CONTROLLERS] + list(VARIANTS.get(profile, ()))
    return [RunSpec(s, c, profile, seed, settings=dict(kw)) for s in SCENARIOS for c, kw in rows
            for seed in seeds_for(c, profile)]


def regress_specs(profile: str) -> list[RunSpec]:
    """The runs behind ``results/reference/<profile>/``: a subset of :func:`table_specs`'s
    default controllers (no variant)."""
    return [sp for sp in table_specs(profile) if not sp.settings
            and sp.seed in REGRESS_LEARNER_SEEDS.get(sp.controller, REGRESS_SEEDS)
            and sp.scenario in REGRESS_LEARNER_SCENARIOS.get(sp.controller, (sp.scenario,))]


def figure_specs(figure: str, profile: str) -> list[RunSpec]:
    """fig4 averages the seeds; the curves, time series and maps use seed 0."""
    scenarios, controllers = FIGURES[figure]
    return [RunSpec(s, c, profile, seed) for s in scenarios for c in controllers
            for seed in (seeds_for(c, profile) if figure == "fig4" else (0,))]


def stand_in(sp: RunSpec, store: RunStore) -> RunSpec:
    """``sp``, or where only a run at another thread count is stored, that run: the same
    method and seed, its float sums in another order (the tables list its threads)."""
    if store.has(sp):
        return sp
    others = store.stored_threads(sp)
    return dataclasses.replace(sp, threads=others[0]) if others else sp


def available(specs: list[RunSpec], store: RunStore, stored_only: bool = False,
              cuda: bool | None = None, stand_ins: bool = True) -> tuple[list[RunSpec], list[tuple[RunSpec, str]]]:
    """The specs to run or read, and those left out with the reason. A run of :data:`GPU_RUNS`
    runs on CUDA where there is one; without, its stored CUDA run is read, or else a stored
    CPU run of the same spec (made by hand, e.g. ``aobench run mag0 pets --profile paper``),
    or it is left out as "needs a GPU". With ``stand_ins``, a run stored only at another
    thread count (``--threads 2``) is read instead of computing the asked one
    (:func:`stand_in`; the regression compares exact keys and passes False).
    ``stored_only``: nothing runs; what is not stored is left out as "not run yet"."""
    if cuda is None:
        import torch
        cuda = torch.cuda.is_available()
    keep, left = [], []
    for sp in specs:
        gpu = sp.controller in GPU_RUNS.get(sp.profile, ())
        on_gpu = dataclasses.replace(sp, device="cuda")
        if gpu and (cuda or store.has(on_gpu)):
            sp = on_gpu
        if stand_ins:
            sp = stand_in(sp, store)
        if gpu and sp.device != "cuda" and not store.has(sp):
            left.append((on_gpu, NEEDS_GPU))
        elif stored_only and not store.has(sp):
            left.append((sp, NOT_RUN_YET))
        else:
            keep.append(sp)
    return keep, left


def stand_in_rows(keep: list[RunSpec], threads: int = 1) -> list[dict]:
    """The runs of ``keep`` read at another thread count than the tables ask (``threads``):
    scenario, controller, seed, threads."""
    return [{"scenario": sp.scenario, "controller": row_name(sp), "seed": sp.seed, "threads": sp.threads}
            for sp in keep if sp.threads != threads]


def not_run_rows(left: list[tuple[RunSpec, str]]) -> list[dict]:
    """The left-out runs as table rows: scenario, controller, seeds (e.g. "0-2"), reason."""
    groups = {}
    for sp, why in left:
        groups.setdefault((sp.scenario, row_name(sp), why), []).append(sp.seed)
    rows = []
    for (scen, ctrl, why), seeds in sorted(groups.items()):
        seeds = sorted(seeds)
        span = f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 1 \
            else ",".join(map(str, seeds))
        rows.append({"scenario": scen, "controller": ctrl, "seeds": span, "runs": len(seeds), "reason": why})
    return rows


def ensure(specs: list[RunSpec], store: RunStore, jobs=None, progress=True) -> dict:
    """Run what is missing (a parallel sweep), then {(scenario, row_name): [StoredRun]}."""
    report = sweep(specs, store.root, jobs=jobs, progress=progress)
    for label, msg in report.failed:
        print(f"aobench: run failed, left out of the report: {label}: {msg}", file=sys.stderr)
    out = {}
    for sp in specs:
        if store.has(sp):
            out.setdefault((sp.scenario, row_name(sp)), []).append(store.load(sp.key()))
    return out

"""Compare freshly built result tables with the committed references.

A Strehl regresses when the new mean leaves the reference's 95 % interval (its mean, for
one seed) widened on each side by its controller's tolerance (:func:`strehl_tolerances`): the
largest difference one key's Strehl was measured to take between two instruction sets
(``isa_spread.csv``, ``python -m suite.tools.isa_spread``), never below the tables' rounding
(``STREHL_RESOLUTION``), the largest of any controller for one not measured; a band contrast when it moves by more than
``CONTRAST_TOLERANCE_DEX`` in log10; a claim when it held in the reference and fails
now. A claim that fails in the reference too is reported ("does not reproduce"), not
counted. A run missing from the new tables is a regression; latency is machine-bound
and only shown.
"""

import math

from ..contrast import CONTRAST_BANDS

__all__ = ["compare", "format_diff", "strehl_tolerances", "STREHL_RESOLUTION", "CONTRAST_TOLERANCE_DEX"]

#: the Strehl tables' rounding (4 decimals): no tolerance is below it
STREHL_RESOLUTION = 1e-4


def strehl_tolerances(spread_rows: list[dict]) -> dict[str | None, float]:
    """{controller: tolerance, None: the tolerance of a controller not measured} from the rows
    of ``isa_spread.csv``: the largest |Strehl difference| of each controller's runs between the
    two instruction sets among the runs stable on both, at least :data:`STREHL_RESOLUTION`; with
    no rows, 0.01 for every one. A run stable on one ISA and not on the other is a finding
    (docs/RESULTS.md names it), not a tolerance."""
    if not spread_rows:
        return {None: 0.01}
    out = {}
    for r in spread_rows:
        out.setdefault(r["controller"], STREHL_RESOLUTION)
        if str(r["stable_a"]) == str(r["stable_b"]) == "True":  # a loop stable on one ISA only is no spread: a flip
            out[r["controller"]] = max(out[r["controller"]], abs(float(r["delta"])))
    return {**out, None: max(out.values())}
CONTRAST_TOLERANCE_DEX = 0.3


def _by_key(rows, *keys):
    return {tuple(r[k] for k in keys): r for r in rows}


def compare(reference: dict, new: dict, tolerances: dict | None = None) -> list[dict]:
    """Rows {what, reference, new, verdict} for every compared number; verdict is
    'ok', 'REGRESSED', 'improved' (past the interval the good way) or 'not reproduced'.
    ``tolerances``: :func:`strehl_tolerances` (default: of ``reference["isa_spread"]``)."""
    tolerances = tolerances or strehl_tolerances(reference.get("isa_spread", []))
    out = []
    ref_s, new_s = _by_key(reference["strehl"], "scenario", "controller"), _by_key(new["strehl"], "scenario", "controller")
    for key, r in sorted(ref_s.items()):
        n = new_s.get(key)
        what = f"Strehl {key[0]}/{key[1]}"
        if n is None:
            out.append({"what": what, "reference": r["strehl_mean"], "new": None, "verdict": "REGRESSED (missing)"})
            continue
        tol = tolerances.get(key[1], tolerances[None])
        lo = (r["strehl_mean"] if r["strehl_lo"] is None else r["strehl_lo"]) - tol  # one seed: no interval
        hi = (r["strehl_mean"] if r["strehl_hi"] is None else r["strehl_hi"]) + tol
        verdict = "ok" if lo <= n["strehl_mean"] <= hi else ("improved" if n["strehl_mean"] > hi else "REGRESSED")
        out.append({"what": what, "reference": f"{r['strehl_mean']} [{r['strehl_lo']}, {r['strehl_hi']}]",
                    "new": f"{n['strehl_mean']} [{n['strehl_lo']}, {n['strehl_hi']}]", "verdict": verdict})
    ref_c, new_c = _by_key(reference["contrast"], "scenario", "controller"), _by_key(new["contrast"], "scenario", "controller")
    for key, r in sorted(ref_c.items()):
        n = new_c.get(key)
        for band in CONTRAST_BANDS:
            col = f"contrast_{band}"
            what = f"contrast {band.replace('_', '–')} λ/D {key[0]}/{key[1]}"
            if n is None:
                out.append({"what": what, "reference": r[col], "new": None, "verdict": "REGRESSED (missing)"})
                continue
            d = math.log10(max(n[col], 1e-30)) - math.log10(max(r[col], 1e-30))
            verdict = "ok" if abs(d) <= CONTRAST_TOLERANCE_DEX else ("improved" if d < 0 else "REGRESSED")
            out.append({"what": what, "reference": r[col], "new": n[col], "verdict": verdict})
    new_claims = {c["claim"]: c for c in new["claims"]}
    for c in reference["claims"]:
        n = new_claims.get(c["claim"], {"status": "not measured", "detail": ""})
        if c["status"] == "holds":
            verdict = "ok" if n["status"] == "holds" else "REGRESSED"
        elif c["status"] == "fails":
            verdict = "improved" if n["status"] == "holds" else "not reproduced"
        else:
            verdict = "ok"
        out.append({"what": f"claim: {c['claim']}", "reference": c["status"], "new": f"{n['status']} ({n['detail']})",
                    "verdict": verdict})
    return out


def format_diff(rows: list[dict], only_changes: bool = False) -> str:
    """A readable table; regressions first."""
    order = {"REGRESSED": 0, "REGRESSED (missing)": 0, "not reproduced": 1, "improved": 2, "ok": 3}
    rows = sorted(rows, key=lambda r: order[r["verdict"]])
    if only_changes:
        rows = [r for r in rows if r["verdict"] != "ok"]
    w = max([len(r["what"]) for r in rows] + [4])
    lines = [f"{'verdict':20s} {'what':{w}s}  reference → new", "-" * (w + 60)]
    lines += [f"{r['verdict']:20s} {r['what']:{w}s}  {r['reference']} → {r['new']}" for r in rows]
    return "\n".join(lines)

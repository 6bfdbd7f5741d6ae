"""``python -m suite.tools.wfs_response [--scenario S] [--loops N]``: the noisy WFS's response
along the KL modes, G = ∂(B⁺C·w)/∂(B⁺v), against the calibration's noise-free G = 1.

The calibration measures the interaction matrix on a flat wavefront without noise, so C·D
is the identity on the controlled KL space. In closed loop the Shack-Hartmann sees a
residual of ~100 nm rms (its spots broaden and leave the 10 × 10-pixel fields in part) and,
at faint guide stars (mag9, mag10), photon and read noise through a thresholded centre of
gravity: both change the response a controller meets. G is measured by central differences: the DM
shows ±``amplitude`` m rms of one KL mode on top of a base wavefront, ``loops`` noise
draws at each sign (the plant's batch dimension), the mean difference of the residual
voltages' KL coefficients per unit coefficient of the command. Base wavefronts: flat, and
the residuals of an integrator loop (gain ``gain``) at ``bases`` frames after ``settle``,
``spacing`` apart, G averaged over them. The plant is the scenario's, seeded with
``seed``; this tool sees the plant, a controller never does.

Printed per group of KL modes: the mean, min and max of G's diagonal, the largest
off-diagonal entry, the range of G's eigenvalues' real parts, and the diagonal's standard
error from the noise draws. ``pets_runaway --plant-response`` puts G into the loop it
linearises (``loop_radius``).
"""

import argparse
import json

import numpy as np
import torch

from scenarios import load_scenario
from suite.calibration import calibrate
from suite.plant import Plant

__all__ = ["wfs_response", "GROUPS"]

GROUPS = ((1, 2), (3, 9), (10, 30), (31, 55), (56, None))  # KL mode numbers from 1, inclusive; None: the last


def wfs_response(scenario: str, profile: str = "ci", seed: int = 0, loops: int = 256,
                 amplitude: float = 50e-9, noise: bool = True, closed_loop: bool = True, gain: float = 0.4,
                 settle: int = 300, bases: int = 4, spacing: int = 50, overrides=()) -> dict:
    """G (K, K) of ``scenario`` (KL coefficients of the residual voltages C·w per KL
    coefficient of the command; the calibration's is the identity), its diagonal's
    standard error (K,) over the ``loops`` noise draws, and the base wavefronts' rms (m).
    ``closed_loop`` False: one flat base. ``overrides``: ``--set`` strings of the scenario."""
    sc = load_scenario(scenario, profile, overrides)
    cal = calibrate(sc)
    C = cal.tensor("reconstructor", "cpu", torch.float32)  # (n_act, n_slopes)
    basis = cal.tensor("kl_basis", "cpu", torch.float64)  # (n_act, K)
    pinv = torch.linalg.pinv(basis).float()  # (K, n_act)
    k_modes = basis.shape[1]
    probe = Plant(sc.plant, batch=loops, seed=seed)  # only its WFS and DM: noise draws in the batch
    if closed_loop:
        loop = Plant(sc.plant, batch=1, seed=seed)
        v = torch.zeros(1, loop.n_actuators)
        base_opds = []
        for t in range(settle + (bases - 1) * spacing + 1):
            if t >= settle and (t - settle) % spacing == 0:
                base_opds.append(loop.residual_opd())
            v = v - gain * (loop.measure() @ C.T)
            loop.apply(v)
            loop.step()
    else:
        base_opds = [torch.zeros(1, probe.pupil.n, probe.pupil.n)]
    G = np.zeros((k_modes, k_modes))
    var = np.zeros(k_modes)
    for base in base_opds:
        base = base.expand(loops, -1, -1)
        for k in range(k_modes):
            unit = probe.dm.surface(basis[:, k].float()[None])  # (1, n, n) a unit coefficient, m
            scale = amplitude / float(probe.rms(unit)[0])  # ±amplitude m rms on the DM
            cmd, d = basis[:, k].float() * scale, (unit * scale).expand(loops, -1, -1)
            diff = (probe.wfs.measure(base + d, noise=noise) - probe.wfs.measure(base - d, noise=noise)) @ C.T
            coef = (diff @ pinv.T).double() / (2 * float(pinv[k] @ cmd))  # (loops, K) per unit coefficient
            G[:, k] += coef.mean(0).numpy() / len(base_opds)
            var[k] += float(coef[:, k].var(correction=int(loops > 1))) / loops / len(base_opds) ** 2
    rms = [float(loop.rms(b)[0]) for b in base_opds] if closed_loop else [0.0]
    return {"G": G, "stderr": np.sqrt(var), "base_rms_m": rms}


def summary(G: np.ndarray, stderr: np.ndarray) -> dict:
    """Per KL group: G's diagonal mean, min, max, and the largest standard error; the
    largest |off-diagonal| and G's eigenvalues' real-part range, over all modes."""
    d, k_modes = np.diag(G), G.shape[0]
    groups = {}
    for lo, hi in GROUPS:
        hi = k_modes if hi is None else hi
        sl = slice(lo - 1, hi)
        groups[f"{lo}-{hi}"] = {"mean": round(float(d[sl].mean()), 3), "min": round(float(d[sl].min()), 3),
                                "max": round(float(d[sl].max()), 3), "stderr": round(float(stderr[sl].max()), 3)}
    ev = np.linalg.eigvals(G).real
    return {"diagonal": groups, "max_offdiagonal": round(float(np.abs(G - np.diag(d)).max()), 3),
            "eigenvalue_real": [round(float(ev.min()), 3), round(float(ev.max()), 3)]}


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m suite.tools.wfs_response")
    p.add_argument("--scenario", default="mag9")
    p.add_argument("--profile", default="ci")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--loops", type=int, default=256, help="noise draws per sign and mode")
    p.add_argument("--amplitude-nm", type=float, default=50.0, help="the poke, nm rms on the DM")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    rows = []
    for closed in (False, True):
        for noise in (False, True):
            r = wfs_response(args.scenario, args.profile, args.seed, args.loops, args.amplitude_nm * 1e-9,
                             noise, closed)
            rows.append({"base": "closed-loop residual" if closed else "flat", "noise": noise,
                         "base_rms_nm": round(1e9 * float(np.mean(r["base_rms_m"])), 1), **summary(r["G"], r["stderr"])})
    if args.json:
        print(json.dumps({"scenario": args.scenario, "profile": args.profile, "rows": rows}))
        return
    print(f"{args.scenario} ({args.profile}): the WFS's response G along the KL modes (calibration: 1)")
    for r in rows:
        groups = "  ".join(f"{k}: {v['mean']:.3f} [{v['min']:.3f}, {v['max']:.3f}] ±{v['stderr']:.3f}"
                           for k, v in r["diagonal"].items())
        print(f"  {r['base']} ({r['base_rms_nm']} nm rms), noise {'on' if r['noise'] else 'off'}: {groups}; "
              f"max |off-diagonal| {r['max_offdiagonal']}, eigenvalues' real part {r['eigenvalue_real']}")


if __name__ == "__main__":
    main()

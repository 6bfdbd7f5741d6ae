"""``make bench-oopao``: OOPAO 1.0 and this plant side by side, closed loop at paper size.

Both loops run the same system on the same CPU in this process: 8 m pupil on 184 pixels
(8 per subaperture), 23 × 23 diffractive Shack-Hartmann (Nyquist, 10 × 10 pixels, photon
and 5 e⁻ read noise, magnitude 9), 24 × 24 Fried DM (coupling 0.45), three frozen-flow
layers (r0 = 15 cm), integrator gain 0.4, 2-frame delay; each simulator with its own
reconstructor (this plant's KL modal C; OOPAO the inverse of its zonal interaction matrix).
OOPAO is an optional extra (``pip install -e '.[oopao]'``, which the make target does);
it is not needed anywhere else in the suite.
"""

import argparse
import time

import numpy as np
import torch

__all__ = ["oopao_loop", "main"]

GAIN = 0.4


def oopao_loop(frames: int, calibrate_stroke: float = 1e-9) -> dict:
    """OOPAO closed loop: {frames/s, setup s, residual rms nm (last half)}."""
    from OOPAO.Atmosphere import Atmosphere
    from OOPAO.DeformableMirror import DeformableMirror
    from OOPAO.ShackHartmann import ShackHartmann
    from OOPAO.Source import Source
    from OOPAO.Telescope import Telescope
    from OOPAO.calibration.InteractionMatrix import InteractionMatrix

    t0 = time.perf_counter()
    tel = Telescope(resolution=23 * 8, diameter=8.0, samplingTime=1 / 500, centralObstruction=0.14)
    ngs = Source(optBand="V", magnitude=9, display_properties=False)
    ngs * tel
    atm = Atmosphere(telescope=tel, r0=0.15, L0=30, windSpeed=[15, 3, 7.5], fractionalR0=[0.7, 0.25, 0.05],
                     windDirection=[0, 45, 90], altitude=[0, 4000, 10000])
    atm.initializeAtmosphere(tel)
    dm = DeformableMirror(telescope=tel, nSubap=23, mechCoupling=0.45, print_dm_properties=False)
    wfs = ShackHartmann(nSubap=23, telescope=tel, lightRatio=0.5, shannon_sampling=True,
                        n_pixel_per_subaperture=10)
    tel * wfs
    calib = InteractionMatrix(ngs, tel, dm, wfs, M2C=np.eye(dm.nValidAct), stroke=calibrate_stroke,
                              nMeasurements=dm.nValidAct, print_time=False)
    reconstructor = calib.M
    tel + atm
    wfs.cam.photonNoise, wfs.cam.readoutNoise = True, 5.0
    dm.coefs = 0
    ngs * tel * dm * wfs
    setup = time.perf_counter() - t0
    previous = np.zeros(wfs.nSignal)  # OOPAO's convention: last frame's slopes → 2-frame delay
    rms = []
    t0 = time.perf_counter()
    for _ in range(frames):
        atm.update()
        tel * dm * wfs
        rms.append(float(np.std(tel.OPD[tel.pupil > 0])))
        dm.coefs = dm.coefs - GAIN * reconstructor @ previous
        previous = wfs.signal.copy()
    seconds = time.perf_counter() - t0
    return {"frames_per_s": frames / seconds, "setup_s": setup,
            "residual_rms_nm": 1e9 * float(np.mean(rms[frames // 2:])), "n_actuators": int(dm.nValidAct),
            "n_slopes": int(wfs.nSignal)}


def aobench_loop(frames: int) -> dict:
    """This plant at paper size (mag9), same gain and loop: {frames/s, setup s, residual rms nm}."""
    from scenarios import load_scenario
    from ..calibration import calibrate
    from ..plant import Plant

    t0 = time.perf_counter()
    s = load_scenario("mag9", "paper")
    plant = Plant(s.plant, seed=0)
    c = calibrate(s).tensor("reconstructor")
    setup = time.perf_counter() - t0
    cmd = torch.zeros(1, plant.n_actuators)
    rms = []
    t0 = time.perf_counter()
    for _ in range(frames):
        cmd = cmd - GAIN * (plant.measure() @ c.T)
        plant.apply(cmd)
        plant.step()
        rms.append(float(plant.rms(plant.residual_opd())))
    seconds = time.perf_counter() - t0
    return {"frames_per_s": frames / seconds, "setup_s": setup,
            "residual_rms_nm": 1e9 * float(np.mean(rms[frames // 2:])), "n_actuators": plant.n_actuators,
            "n_slopes": int(c.shape[1])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args(argv)
    try:
        import OOPAO  # noqa: F401
    except ImportError:
        raise SystemExit("OOPAO is not installed: make bench-oopao installs it (pip install -e '.[oopao]')")
    rows = [("aobench (this plant)", aobench_loop(args.frames)), ("OOPAO 1.0", oopao_loop(args.frames))]
    from .bench import host
    print(f"Closed loop at paper size, mag 9, {args.frames} frames, CPU, torch threads {torch.get_num_threads()}; "
          f"host: {host()}")
    print("| simulator | frames/s | setup s (incl. calibration) | residual rms nm (2nd half) | actuators | slopes |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, r in rows:
        print(f"| {name} | {r['frames_per_s']:.1f} | {r['setup_s']:.1f} | {r['residual_rms_nm']:.0f} | "
              f"{r['n_actuators']} | {r['n_slopes']} |")
    print(f"speed ratio aobench / OOPAO: {rows[0][1]['frames_per_s'] / rows[1][1]['frames_per_s']:.1f}×")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

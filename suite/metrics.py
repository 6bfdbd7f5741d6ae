"""Loop metrics: Maréchal Strehl, residual rms, stability, latency (numpy, float64), and the
paper's reward (torch)."""

import math

import numpy as np

__all__ = ["marechal_strehl", "strehl_per_frame", "find_instability", "latency_summary", "voltage_reward"]


def voltage_reward(residual_voltages, dim=-1):
    """The paper's reward −‖r‖², r = C·w the residual voltages (m), summed over ``dim``
    (the actuators: (…, n_act) with dim −1, or actuator images (…, H, W) zero off the
    actuators with dim (−2, −1)); m². The loop, the gymnasium env and PETS's planner use it."""
    return -residual_voltages.pow(2).sum(dim)


def marechal_strehl(rms_m: np.ndarray, wavelength: float, axis=-1) -> np.ndarray:
    """exp(−(2π/λ)²·⟨σ²⟩) from per-frame piston-removed rms σ (m), averaged along ``axis``."""
    k = 2 * math.pi / wavelength
    return np.exp(-(k ** 2) * np.mean(np.asarray(rms_m, dtype=np.float64) ** 2, axis=axis))


def strehl_per_frame(rms_m: np.ndarray, wavelength: float) -> np.ndarray:
    """Per-frame Maréchal Strehl exp(−(2π σ_t/λ)²), same shape as ``rms_m``."""
    return np.exp(-((2 * math.pi / wavelength) * np.asarray(rms_m, dtype=np.float64)) ** 2)


def find_instability(residual_rms: np.ndarray, open_loop_rms: np.ndarray, factor: float,
                     window: int, start: int = 0) -> np.ndarray:
    """Last frame of the first unstable window starting at ≥ ``start``, −1 if none; (B,).

    A loop is unstable when its residual rms, averaged over ``window`` frames, exceeds
    ``factor`` × the run's rms open-loop turbulence (a stable reference: the open-loop rms
    of a small pupil swings by ×2 within a run). The SH saturates a diverging
    loop at a few hundred nm instead of letting it blow up, so a NaN test is not enough;
    non-finite residuals count as unstable too. Arrays are (B, T).
    """
    r = np.nan_to_num(np.asarray(residual_rms, dtype=np.float64), nan=np.inf)
    o = np.asarray(open_loop_rms, dtype=np.float64)
    b, t = r.shape
    out = np.full(b, -1, dtype=np.int64)
    if t < window:
        window = t
    kernel = np.ones(window) / window
    for i in range(b):
        rm = np.convolve(r[i], kernel, mode="valid")
        bad = np.flatnonzero(~(rm <= factor * np.sqrt(np.mean(o[i] ** 2))))
        bad = bad[bad >= start]  # windows that begin after the transient
        if bad.size:
            out[i] = int(bad[0] + window - 1)
    return out


def latency_summary(seconds: list[float]) -> dict:
    """Median and 99th percentile in ms of per-step controller times (s)."""
    ms = np.asarray(seconds) * 1e3
    if ms.size == 0:
        return {"latency_ms_p50": None, "latency_ms_p99": None}
    return {"latency_ms_p50": round(float(np.percentile(ms, 50)), 4),
            "latency_ms_p99": round(float(np.percentile(ms, 99)), 4)}

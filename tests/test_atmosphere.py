"""Infinite frozen-flow screens against von Kármán theory."""

import math

import numpy as np
import pytest
import torch
from scipy.integrate import quad
from scipy.special import j1

from suite.optics.atmosphere import R0_WAVELENGTH, InfiniteLayer, LayerSpec, cubic_weights
from suite.optics.pupil import make_pupil
from suite.optics.vonkarman import phase_psd, structure_function

K = 2 * math.pi / R0_WAVELENGTH  # OPD (m) → phase (rad) at the r0 wavelength
R0, L0 = 0.15, 30.0


def _layer(n, pixel, batch, seed, speed=15.0, direction=0.0):
    g = torch.Generator().manual_seed(seed)
    return InfiniteLayer(LayerSpec(R0, speed, direction, L0), n, pixel, batch, g, dtype=torch.float64)


@pytest.fixture(scope="module")
def paper_layer():
    """256 independent 8 m screens at paper sampling (184 px): ±3 % sampling error at 4 m."""
    return _layer(184, 8.0 / 184, 256, seed=11)


def _piston_removed_variance_theory(D, eps, r0, L0):
    """σ² = ∫ 2πf W(f) [1 − |A(f)|²] df for an annular pupil (A its normalised transform)."""
    def amp(f):
        x = np.pi * D * f
        a = lambda u: 2 * j1(u) / u if u > 0 else 1.0
        return (a(x) - eps ** 2 * a(eps * x)) / (1 - eps ** 2)
    g = lambda f: 2 * np.pi * f * phase_psd(f, r0, L0) * (1 - amp(f) ** 2)
    edges = np.r_[1e-6, np.logspace(-4, 3, 200)]
    return sum(quad(g, a, b, limit=200)[0] for a, b in zip(edges[:-1], edges[1:]))


def _sf_ratio(opd, lag_px, pixel):
    ph = opd.numpy() * K
    dx = ((ph[:, :, lag_px:] - ph[:, :, :-lag_px]) ** 2).mean()
    dy = ((ph[:, lag_px:, :] - ph[:, :-lag_px, :]) ** 2).mean()
    th = structure_function(lag_px * pixel, R0, L0)
    return dx / th, dy / th


@pytest.mark.parametrize("lag_m", [0.1, 0.5, 1.0, 2.0, 4.0])
def test_structure_function_matches_von_karman(paper_layer, lag_m):
    pixel = 8.0 / 184
    lag = round(lag_m / pixel)
    for rx, ry in [_sf_ratio(paper_layer.opd(), lag, pixel)]:
        assert abs(rx - 1) < 0.10 and abs(ry - 1) < 0.10, (lag_m, rx, ry)


@pytest.mark.parametrize("direction", [0.0, 90.0, 180.0, 270.0])
def test_statistics_hold_after_a_long_run_and_at_half_pixel_offsets(direction):
    """The AR-extended screen (no initial content left) at the worst sub-pixel offset,
    grown from each of the four edges."""
    pixel = 8.0 / 184
    layer = _layer(184, pixel, 64, seed=5, direction=direction)
    for _ in range(600):  # 0.69 px/frame: > 400 new columns, the window is fully renewed
        layer.advance(0.002)
    layer.position[:] = 0.5
    for lag_m in (0.1, 0.5, 1.0):
        rx, ry = _sf_ratio(layer.opd(), round(lag_m / pixel), pixel)
        assert abs(rx - 1) < 0.10 and abs(ry - 1) < 0.10, (lag_m, rx, ry)


def test_piston_removed_variance_over_the_pupil(paper_layer):
    pupil = make_pupil(8.0, 0.14, 23, 8)
    m = torch.as_tensor(pupil.mask)
    ph = paper_layer.opd()[:, m] * K
    measured = ph.var(dim=1, unbiased=False).mean().item()
    theory = _piston_removed_variance_theory(8.0, 0.14, R0, L0)
    assert measured == pytest.approx(theory, rel=0.10)


@pytest.mark.parametrize("direction,shift", [(0.0, (0, 1)), (90.0, (1, 0)), (45.0, (1, 1)), (180.0, (0, -1))])
def test_frozen_flow_moves_at_the_set_speed_and_direction(direction, shift):
    """Speed chosen so the screen moves a whole pixel per frame along (row, col) = shift."""
    pixel, dt = 0.05, 0.002
    speed = math.hypot(*shift) * pixel / dt
    layer = _layer(32, pixel, 2, seed=1, speed=speed, direction=direction)
    before = layer.opd().clone()
    layer.advance(dt)
    after = layer.opd()
    dy, dx = shift
    ys, xs = slice(max(dy, 0), 32 + min(dy, 0)), slice(max(dx, 0), 32 + min(dx, 0))
    yo, xo = slice(max(-dy, 0), 32 + min(-dy, 0)), slice(max(-dx, 0), 32 + min(-dx, 0))
    # content at x moves to x + v·dt: after[x + shift] == before[x]
    torch.testing.assert_close(after[:, ys, xs], before[:, yo, xo], rtol=1e-9, atol=1e-15)
    assert not torch.allclose(after, before)


def test_no_periodicity_over_a_long_run():
    """A wrapped (periodic) screen would repeat the pupil's phase; ours never does."""
    pixel, n = 0.1, 24
    layer = _layer(n, pixel, 1, seed=3, speed=50.0)  # 0.1 m = 1 px per frame
    frames = []
    for _ in range(400):  # the pupil travels 40 m ≈ 15 windows
        layer.advance(0.002)
        frames.append(layer.opd()[0].flatten().numpy().copy())
    f = np.array(frames)
    f = (f - f.mean(1, keepdims=True)) / f.std(1, keepdims=True)
    corr = f @ f.T / f.shape[1]
    far = np.abs(np.triu(corr, k=50))  # pairs ≥ 50 frames (≥ 5 m, 2 pupils) apart
    assert far.max() < 0.9


def test_cubic_weights_interpolate_exactly_at_nodes_and_sum_to_one():
    assert cubic_weights(0.0) == (0.0, 1.0, 0.0, 0.0)
    for t in (0.1, 0.5, 0.9):
        assert sum(cubic_weights(t)) == pytest.approx(1.0)


@pytest.mark.parametrize("direction,axis", [(0.0, 1), (90.0, 0), (180.0, 1), (270.0, 0)])
def test_a_wind_along_an_axis_extends_the_screen_along_that_axis_only(direction, axis, monkeypatch):
    """cos(90°) ≈ 6e-17 must not count as a cross-wind (each frame one line added and one
    dropped on the other axis, for nothing)."""
    layer = _layer(32, 8.0 / 184, 1, seed=2, direction=direction)
    axes = []
    extend = layer._extend
    monkeypatch.setattr(layer, "_extend", lambda a, side: (axes.append(a), extend(a, side)))
    for _ in range(20):
        layer.advance(0.002)
    assert len(axes) in (13, 14) and set(axes) == {axis}  # 20 frames × 0.69 px = 13.8 lines

"""AR(2) identification, the Riccati solver, the Kalman filter and the delayed LQ law."""

import control
import numpy as np
import pytest
import torch
from filterpy.kalman import KalmanFilter

from controllers.ar2 import AR2Model, autocovariance, identify_ar2, spectral_radius
from controllers.lqg import delay_control_gain, kalman_filter_gain, kalman_update, transition_matrix
from controllers.riccati import solve_dare


def simulate_ar2(a, q, r, frames, seed=0, burn=500):
    """AR(2) processes (T, N) with coefficients a (N, 2), process variance q, plus white noise r."""
    rng = np.random.default_rng(seed)
    a = np.asarray(a, dtype=float)
    n = len(a)
    x = np.zeros((frames + burn, n))
    nu = rng.normal(size=x.shape) * np.sqrt(q)
    for t in range(2, frames + burn):
        x[t] = a[:, 0] * x[t - 1] + a[:, 1] * x[t - 2] + nu[t]
    x = x[burn:]
    return x, x + rng.normal(size=x.shape) * np.sqrt(r)


A_TRUE = np.array([[1.6, -0.7], [1.9, -0.92], [0.5, 0.3], [0.2, -0.5], [-0.4, 0.2], [1.2, -0.36]])


def test_ar2_fit_recovers_coefficients_and_variances_through_noise():
    q = np.array([1.0, 0.1, 2.0, 1.0, 1.0, 0.5])
    r = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    _, z = simulate_ar2(A_TRUE, q, r, 100_000)
    m = identify_ar2(z)
    np.testing.assert_allclose(m.a, A_TRUE, atol=0.03)
    np.testing.assert_allclose(m.process_var, q, rtol=0.1)
    # with white measurement noise as large as the process variance, still consistent
    r = np.array([1.0, 0.5, 1.0, 0.5, 0.5, 1.0])
    _, z = simulate_ar2(A_TRUE, q, r, 200_000, seed=1)
    m = identify_ar2(z)
    np.testing.assert_allclose(m.a, A_TRUE, atol=0.06)
    np.testing.assert_allclose(m.noise_var, r, rtol=0.15)
    np.testing.assert_allclose(m.process_var, q, rtol=0.25)


@pytest.mark.parametrize("a", [[1.2, 0.3], [1.0, 0.0], [2.0, -1.0], [0.0, 1.05], [-1.5, 0.6]])
def test_ar2_fit_is_stable_even_on_data_from_an_unstable_process(a):
    _, z = simulate_ar2([a], [1.0], [0.1], 300, burn=0)
    assert np.isfinite(z).all() and np.abs(z).max() > 10  # the data did run away or wander
    m = identify_ar2(z, radius=0.999)
    assert spectral_radius(m.a)[0] <= 0.999 + 1e-9
    assert (m.process_var > 0).all() and (m.noise_var > 0).all()


def test_autocovariance_of_white_noise():
    z = np.random.default_rng(3).normal(size=(50_000, 4)) * 2.0
    c = autocovariance(z, 3)
    np.testing.assert_allclose(c[0], 4.0, rtol=0.03)
    assert np.abs(c[1:]).max() < 0.1


def test_doubling_riccati_matches_python_control():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.normal(size=(1, 3, 3)) * 0.5
        b = rng.normal(size=(1, 3, 1))
        q = np.eye(3)[None] * rng.uniform(0.1, 2)
        r = np.array([[[rng.uniform(0.1, 2)]]])
        x_ref, _, _ = control.dare(a[0], b[0], q[0], r[0])
        np.testing.assert_allclose(solve_dare(a, b, q, r)[0], x_ref, rtol=1e-8, atol=1e-10)


def test_kalman_gain_matches_dlqe_and_filterpy():
    model = AR2Model(np.array([[1.6, -0.7]]), np.array([0.3]), np.array([1.0]))
    gain, prior = kalman_filter_gain(model)
    a = transition_matrix(model.a)[0]
    _, p_ref, _ = control.dlqe(a, np.array([[1.0], [0.0]]), np.array([[1.0, 0.0]]), [[0.3]], [[1.0]])
    np.testing.assert_allclose(prior[0], p_ref, rtol=1e-7)
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F, kf.H, kf.Q, kf.R = a, np.array([[1.0, 0.0]]), np.diag([0.3, 0.0]), np.array([[1.0]])
    for _ in range(500):
        kf.predict()
        kf.update(np.array([0.0]))
    np.testing.assert_allclose(kf.K[:, 0], gain[0], rtol=1e-7)


def test_steady_state_kalman_reaches_the_riccati_error_variance():
    a = A_TRUE[:4]
    q = np.array([1.0, 0.1, 2.0, 1.0])
    r = np.array([1.0, 2.0, 0.5, 3.0])
    phi, z = simulate_ar2(a, q, r, 60_000, seed=5)
    model = AR2Model(a, q, r)
    gain, prior = kalman_filter_gain(model)
    h = np.array([1.0, 0.0])
    posterior = prior - np.einsum("ni,nj->nij", gain, prior @ h)  # (I − M H) P
    at, mt = torch.as_tensor(a), torch.as_tensor(gain)
    state = torch.zeros(len(a), 2, dtype=torch.float64)
    est = np.empty_like(phi)
    for t in range(len(z)):
        state = kalman_update(state, torch.as_tensor(z[t]), at, mt)
        est[t] = state[:, 0].numpy()
    err = (est - phi)[1000:].var(axis=0)
    np.testing.assert_allclose(err, posterior[:, 0, 0], rtol=0.05)
    assert (err < r).all()  # the filter beats the raw measurement


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_delayed_lq_law_is_the_d_step_prediction_for_small_weight(delay):
    a = A_TRUE
    k = delay_control_gain(a, delay, 1e-8)
    comp = transition_matrix(a)
    power = np.linalg.matrix_power(comp, delay)  # φ̂_{t+d} = [A^d x]_0
    np.testing.assert_allclose(k[:, :2], power[:, 0, :], atol=1e-3)
    np.testing.assert_allclose(k[:, 2:], 0.0, atol=1e-3)


def test_kalman_gain_of_a_nearly_unit_root_mode_is_finite():
    # AR(2) root at the stability margin with q/r = 1.3e-4, as POL telemetry at low flux gives
    model = AR2Model(np.array([[1.89615463, -0.89625748]]), np.array([1.3e-4]), np.array([1.0]))
    gain, prior = kalman_filter_gain(model)
    _, p_ref, _ = control.dlqe(transition_matrix(model.a)[0], np.array([[1.0], [0.0]]), np.array([[1.0, 0.0]]),
                               [[1.3e-4]], [[1.0]])
    np.testing.assert_allclose(prior[0], p_ref, rtol=1e-10)
    assert np.isfinite(gain).all() and 0 < gain[0, 0] < 1
    # the filter Riccati equation holds at the solution
    a, h = transition_matrix(model.a)[0], np.array([[1.0, 0.0]])
    p = prior[0]
    rhs = a @ (p - p @ h.T @ h @ p / (h @ p @ h.T + 1.0)) @ a.T + np.diag([1.3e-4, 0.0])
    np.testing.assert_allclose(p, rhs, rtol=1e-8)

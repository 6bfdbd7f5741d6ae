"""The error budget of a stored run (suite/tools/error_budget.py): known answers for the modal
split, the replay against the stored residual, and the integrator's law in the split."""

import numpy as np
import pytest
import torch

from scenarios import load_scenario
from suite.calibration import calibrate
from suite.errors import AobenchError
from suite.plant import Plant
from suite.store import RunSpec, RunStore, default_store_root
from suite.tools.error_budget import ModalSplit, error_budget, main, mode_groups, view_split


@pytest.fixture(scope="module")
def ci_split():
    s = load_scenario("mag0", "ci")
    plant = Plant(s.plant, seed=3)
    return plant, ModalSplit(plant, calibrate(s))


def test_a_wavefront_made_of_controlled_modes_is_all_controlled_and_seen_as_it_is(ci_split):
    """A DM shape of 20 nm rms in the controlled KL modes: least squares gives its
    coefficients back (1e-5), nothing is fitting error or outside the modes, and the
    noise-free WFS sees it within 2 % (the SH is linear at 20 nm; C·D = 1 on the modes)."""
    plant, m = ci_split
    c = torch.randn(4, m.kl.shape[1], generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    c *= 20e-9 / c.norm(dim=1, keepdim=True)
    opd = plant.dm.surface((c @ m.kl.T).float()) * plant._mask_f
    out = m.split(opd, plant.wfs.measure(opd, noise=False))
    assert np.linalg.norm(out["true"] - c.numpy()) < 1e-5 * np.linalg.norm(c)
    assert np.linalg.norm(out["clean"] - out["true"]) < 0.02 * np.linalg.norm(c)
    assert np.sqrt(out["fitting"].max()) < 1e-3 * 20e-9 and np.sqrt(out["uncontrolled"].max()) < 0.01 * 20e-9
    assert np.allclose(out["seen"], out["clean"])  # the slopes given are the noise-free ones


def test_the_reward_weighs_a_mode_by_its_voltage_norm(ci_split):
    """A static 20 nm rms of one KL mode on the DM, no turbulence: the noise-free WFS's reward
    −‖C·w‖² is −a²·‖B_k‖² (C·D·B = B on the controlled modes; the SH linear at 20 nm), within
    3 %, for tip and for the last mode; so the ``weight`` the budget prints is the reward's
    own, and the last mode counts over 100× tip-tilt."""
    plant, m = ci_split
    weight = np.square(m.kl.numpy()).sum(0)
    for k in (0, m.kl.shape[1] - 1):
        c = torch.zeros(1, m.kl.shape[1], dtype=torch.float64)
        c[0, k] = 20e-9
        opd = plant.dm.surface((c @ m.kl.T).float()) * plant._mask_f
        out = m.split(opd, plant.wfs.measure(opd, noise=False))
        assert -out["reward"][0] == pytest.approx(20e-9 ** 2 * weight[k], rel=0.03)
    assert weight[-1] > 100 * weight[0]


def test_the_fitting_error_has_no_controlled_part_and_the_wfs_aliases_it(ci_split):
    """Turbulence less its least-squares DM fit: all of it is fitting error, none is in the
    modes (< 1e-3 nm), yet the WFS reports modes: aliasing, a third of its rms or more."""
    plant, m = ci_split
    phi = plant.turbulence_opd()
    r = phi.flatten(1)[:, m.inside].double()
    r = r - r.mean(1, keepdim=True)
    rest = torch.zeros_like(phi.flatten(1), dtype=torch.float64)
    rest[:, m.inside] = r - (r @ m.dm_basis) @ m.dm_basis.T
    rest = rest.view_as(phi).float()
    out = m.split(rest, plant.wfs.measure(rest, noise=False))
    fitting = np.sqrt(out["fitting"][0])
    assert abs(fitting - np.sqrt(out["residual"][0])) < 1e-4 * fitting
    assert np.linalg.norm(out["true"]) < 1e-12
    assert np.linalg.norm(out["clean"]) > fitting / 3


def test_under_misregistration_the_controlled_part_is_the_least_squares_projection():
    """On the 28 % misregistered DM the KL modes' surfaces are no longer orthonormal (R far
    from 1). Σa² is still the variance of the turbulence's least-squares fit on those
    surfaces, computed here independently (numpy's lstsq on the DM's surfaces of B): the
    coefficients are on the surfaces orthonormalised in KL order. The sum of the KL
    coefficients' squares misses it by percents."""
    s = load_scenario("mag0-mr28", "ci")
    plant = Plant(s.plant, seed=1)
    cal = calibrate(s)
    m = ModalSplit(plant, cal)
    assert (m.to_pupil - torch.eye(m.to_pupil.shape[0], dtype=torch.float64)).abs().max() > 0.05
    opd = plant.turbulence_opd()
    out = m.split(opd, plant.wfs.measure(opd, noise=False))
    surfaces = plant.dm.surface(torch.as_tensor(cal.kl_basis.T, dtype=torch.float32)).flatten(1)[:, m.inside]
    surfaces = surfaces.double().numpy().T
    surfaces -= surfaces.mean(0)
    r = opd.flatten(1)[0, m.inside].double().numpy()
    r -= r.mean()
    coef = np.linalg.lstsq(surfaces, r, rcond=None)[0]
    fitted = np.square(surfaces @ coef).mean()
    assert np.square(out["true"]).sum() == pytest.approx(fitted, rel=1e-8)
    assert abs(np.square(coef).sum() / fitted - 1) > 0.01


def test_the_view_split_gives_back_a_known_gain_and_noise():
    """â = 0.8·â⁰ + n with n independent of â⁰ (rms 5 of 10 per coefficient): g = 0.8 and
    the noise's rms, within the sampling error of 20 000 frames."""
    rng = np.random.default_rng(1)
    true = rng.normal(0, 10, (20000, 3))
    clean = true + rng.normal(0, 4, (20000, 3))
    noise = rng.normal(0, 5, (20000, 3))
    v = view_split(true, 0.8 * clean + noise, clean)
    assert abs(v["gain"] - 0.8) < 0.005
    assert abs(v["noise"] - 5 * np.sqrt(3)) < 0.02 * 5 * np.sqrt(3)
    assert abs(v["wfs_error"] - 4 * np.sqrt(3)) < 0.02 * 4 * np.sqrt(3)
    assert abs(v["cross"]) < 0.05 * v["true"] ** 2  # e independent of a here


def test_mode_groups_end_at_the_last_mode():
    assert mode_groups(67) == [(1, 2), (3, 9), (10, 30), (31, 67)]
    assert mode_groups(381) == [(1, 2), (3, 9), (10, 30), (31, 100), (101, 250), (251, 381)]
    assert mode_groups(5) == [(1, 2), (3, 5)]


def test_a_replayed_run_gives_back_its_residual_and_follows_the_integrators_law():
    """Two integrator gains on the same seed: the replay gives back each run's residual rms
    (1e-6), the reward is the run's, the fitting error is the same for both (the DM's range
    holds every command) while the controlled part is not, and the integrator's increment is
    its gain times the WFS's view in every KL group."""
    for g in (0.3, 0.6):
        RunStore(default_store_root()).get(RunSpec("mag0", "integrator", "ci", 0, settings={"gain": g}, frames=300))
    rows = [error_budget("integrator", "mag0", "ci", 0, settings={"gain": g}, frames=300) for g in (0.3, 0.6)]
    for g, r in zip((0.3, 0.6), rows):
        assert r["replay_error"] < 1e-6
        assert r["reward_um2"] == pytest.approx(r["stored_reward_um2"], rel=1e-6)
        for m in r["modes"]:
            assert abs(m["increment_nm"] - g * m["seen_nm"]) < 0.01 * g * m["seen_nm"] + 0.1
        assert r["modes"][-1]["reward_share"] > 0.9 and r["modes"][-1]["weight"] > 100 * r["modes"][0]["weight"]
        assert r["gain"] == pytest.approx(1, abs=0.05) and r["noise_nm"] < 0.05 * r["seen_nm"]  # mag0: bright
    assert rows[0]["fitting_nm"] == pytest.approx(rows[1]["fitting_nm"], abs=0.1)
    assert rows[0]["true_nm"] != rows[1]["true_nm"]


def test_a_run_not_in_the_store_is_one_error_line_and_is_not_computed(capsys):
    spec = RunSpec("mag9", "integrator", "ci", 7, settings={"gain": 0.5}, frames=50)
    with pytest.raises(AobenchError, match="no stored run of integrator on mag9"):
        error_budget("integrator", "mag9", "ci", 7, settings={"gain": 0.5}, frames=50)
    assert not RunStore(default_store_root()).has(spec)
    with pytest.raises(SystemExit, match="^error: no stored run"):
        main(["integrator", "--scenario", "mag9", "--seed", "7"])


def test_a_plot_folder_that_cannot_be_written_stops_before_any_replay(tmp_path):
    (tmp_path / "afile").write_text("")
    with pytest.raises(SystemExit, match="^error: --plot .*afile: is a file, not a folder"):
        main(["integrator", "--plot", str(tmp_path / "afile" / "budget.png")])


def test_the_theoretical_limit_nulls_its_noise_free_view_so_its_controlled_residual_is_the_aliasing():
    """``theoretical`` iterates c ← c − C·w⁰ inside the frame until the update is 1e-3 of the
    command: its noise-free view â⁰ = a + e is ~0, so its controlled-mode residual is minus
    the WFS's error (e = −a in every group, 2⟨a, e⟩ = −2‖a‖²). Its slopes were measured before
    its command landed, so its view is NaN."""
    spec = RunSpec("mag0", "theoretical", "ci", 0, frames=200)
    RunStore(default_store_root()).get(spec)
    r = error_budget("theoretical", "mag0", "ci", 0, frames=200)
    assert r["replay_error"] < 1e-6 and np.isnan(r["seen_nm"]) and np.isnan(r["reward_um2"])
    assert r["true_nm"] > 30
    for m in r["modes"] + [r]:
        assert m["wfs_error_nm"] == pytest.approx(m["true_nm"], rel=0.02, abs=0.2)
        assert m["cross_nm2"] == pytest.approx(-2 * m["true_nm"] ** 2, rel=0.04)


def test_a_run_without_telemetry_is_one_error_line(tmp_path):
    """A run restored from the archive has no telemetry, so nothing to replay: one line saying how to get it."""
    store = RunStore(tmp_path, archive=None)
    run = store.get(RunSpec("mag9", "integrator", "ci", 3, settings={"gain": 0.5}, frames=40), progress=False)
    run.telemetry_path.unlink()
    with pytest.raises(AobenchError, match="has no telemetry.*restored from the archive.*--force"):
        error_budget("integrator", "mag9", "ci", 3, settings={"gain": 0.5}, frames=40, store=store)

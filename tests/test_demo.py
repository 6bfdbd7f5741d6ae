"""The demo's table: a run that fails leaves its row out, and the demo then fails with its reason."""

import types

import numpy as np
import pytest

from suite.errors import AobenchError
from suite.sweep import SweepReport
from suite.tools import demo as demo_module


def test_a_failed_run_leaves_the_others_table_and_figure_then_is_the_error(monkeypatch, tmp_path):
    reason = "controllers.pets.cpu_kernel: the PETS CPU kernel needs a C++ compiler (g++, c++ or $CXX)"
    monkeypatch.setattr(demo_module, "registry", lambda: {"integrator": None, "pets": None})
    monkeypatch.setattr(demo_module, "sweep", lambda specs, root: SweepReport(failed=[("mag0/ci/pets/seed 0", reason)]))
    summary = {"controller": "integrator", "strehl_h": 0.83, "residual_rms_nm": 111.0, "latency_ms_p50": 0.03,
               "latency_ms_p99": 0.07, "stable": True, "learning_frames": 0}
    run = types.SimpleNamespace(summary=summary, frames={"residual_rms_m": np.full((1, 1000), 111e-9)})
    asked = []
    store = types.SimpleNamespace(root=tmp_path, get=lambda sp: asked.append(sp.controller) or run, has=lambda sp: False)
    with pytest.raises(AobenchError, match=r"demo: 1 run\(s\) failed, left out of the table: mag0/ci/pets/seed 0: "
                                           r"controllers\.pets\.cpu_kernel: the PETS CPU kernel needs a C\+\+ compiler"):
        demo_module.demo("mag0", "ci", str(tmp_path), store=store)
    assert asked == ["integrator"]
    table = (tmp_path / "mag0-ci" / "table.txt").read_text()
    assert "integrator" in table and "pets" not in table
    assert (tmp_path / "mag0-ci" / "strehl.png").stat().st_size > 0
    monkeypatch.setattr(demo_module, "sweep", lambda specs, root: SweepReport(
        failed=[("mag0/ci/integrator/seed 0", "boom"), ("mag0/ci/pets/seed 0", reason)]))
    with pytest.raises(AobenchError, match="demo: every run failed: mag0/ci/integrator/seed 0: boom; mag0/ci/pets"):
        demo_module.demo("mag0", "ci", str(tmp_path), store=store)


@pytest.mark.parametrize("kwargs,message", [
    ({"seed": -1}, r"^--seed -1: must be in \[0, 2\^63\)$"),
    ({"device": "tpu"}, r"^unknown device 'tpu'; valid choices: cpu, cuda$"),
])
def test_a_bad_seed_or_device_is_one_error_before_any_run(monkeypatch, tmp_path, kwargs, message):
    monkeypatch.setattr(demo_module, "sweep", lambda specs, root: pytest.fail("no run may start"))
    with pytest.raises(AobenchError, match=message):
        demo_module.demo("mag0", "ci", str(tmp_path / "out"), **kwargs)
    assert not (tmp_path / "out").exists()

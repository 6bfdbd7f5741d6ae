"""Tables, claims, regression and figures of the reporting layer."""

import copy
from pathlib import Path

import numpy as np
import pytest

from suite.report import read_tables
from suite.report.figures import FIGURE_FILES, draw
from suite.report.regress import compare, format_diff
from suite.report.statistics import mean_interval
from suite.report.tables import _paired, build_tables, check_claims, frames_to_converge, frames_to_pass, write_tables
from suite.store import RunSpec, RunStore, parse_row_name, row_name
from suite.sweep import expand

REFERENCE = Path(__file__).resolve().parent.parent / "results" / "reference" / "ci"


def test_the_mean_interval_brackets_the_mean_like_a_t_interval():
    v = np.random.default_rng(1).normal(0.8, 0.01, 20)
    st = mean_interval(v)
    assert st["lo"] < v.mean() < st["hi"] and st["method"] == "BCa" and not st["few_seeds"]
    assert st["hi"] - st["lo"] == pytest.approx(2 * 2.09 * v.std(ddof=1) / np.sqrt(20), rel=0.3)  # t(19)
    assert mean_interval([0.5])["lo"] is None  # a single seed has no interval


def test_frames_to_pass_and_to_converge():
    curve = [{"frames_end": 400 * (i + 1), "reward": [r]} for i, r in enumerate([-9.0, -5.0, -2.2, -2.0, -2.1])]
    assert frames_to_pass(curve, -3.0) == 1200 and frames_to_pass(curve, -1.0) is None
    assert frames_to_converge(curve) == 1200  # -2.2 is within 10 % of the last -2.1
    assert frames_to_converge(curve[:3]) is None  # only the last episode itself is "converged"
    # the plateau (episodes starting from frame 2000) scatters by s = 0.46 around -2.125: one
    # episode 0.58 off its mean is within 2 s, the turbulence's luck; one 1.4 off is a relapse
    noisy = [{"frames_end": 400 * (i + 1), "reward": [r]}
             for i, r in enumerate([-9.0, -5.0, -2.1, -2.7, -2.1, -1.6, -2.4, -2.6, -1.9])]
    assert frames_to_converge(noisy) is None  # against the last episode alone, within 10 %
    assert frames_to_converge(noisy, plateau_from=2000) == 1200
    noisy[3]["reward"] = [-3.5]
    assert frames_to_converge(noisy, plateau_from=2000) == 2000


class _Run:
    def __init__(self, seed, strehl):
        self.summary = {"seed": seed, "strehl_h": strehl}


MEANS = (("integrator", 0.80), ("lqg", 0.82), ("eof", 0.83), ("pets", 0.5), ("theoretical", 0.86))
SCENARIOS = ("mag0", "mag9", "mag10", "mag0-mr28")


def _paired_rows(means=MEANS, noise=0.004):
    """The paired table of 3 seeds per controller: seed k adds the same 0.01·k to every
    controller (shared turbulence) plus its own ±noise."""
    wiggle = np.array([[1, -1, 0], [0, 1, -1], [-1, 0, 1], [1, 0, -1], [0, -1, 1]]) * noise
    runs = {(s, c): [_Run(k, m + 0.01 * k + wiggle[i, k]) for k in range(3)]
            for s in SCENARIOS for i, (c, m) in enumerate(means)}
    return _paired(runs)


def _tables():
    strehl = [{"scenario": s, "controller": c, "seeds": 3, "strehl_mean": m, "strehl_lo": m - 0.005,
               "strehl_hi": m + 0.005, "interval": "rough (n < 5)", "stable_fraction": 1.0,
               "reward_per_frame_um2": -1.0}
              for s in SCENARIOS for c, m in MEANS]
    contrast = [{"scenario": "mag0", "controller": "integrator", "seeds": 3, "contrast_2_5": 1e-3,
                 "contrast_5_8": 5e-4, "contrast_8_11": 4e-4, "contrast_12_15": 3e-4}]
    learning = [{"scenario": "mag0", "controller": "pets", "seeds": 1, "budget_frames": 1600,
                 "frames_to_pass_integrator": None, "passed_fraction": 0.0, "frames_to_converge": 1400,
                 "final_episode_strehl": 0.1}]
    t = {"strehl": strehl, "paired": _paired_rows(), "learning": learning, "latency": [], "contrast": contrast}
    t["claims"] = check_claims(t)
    return t


def test_claims_are_checked_honestly():
    claims = {c["claim"]: c["status"] for c in _tables()["claims"]}
    assert claims["pets beats the integrator at mag0"] == "fails"
    assert claims["pets passes the integrator's reward within about 1600 frames at mag0"] == "fails"
    assert claims["pets converges by about 4000 frames at mag0"] == "holds"
    assert claims["lqg beats the integrator at mag0 (suite)"] == "holds"
    assert claims["the theoretical limit is the best at mag9 (suite)"] == "holds"
    assert claims["po4ao beats the integrator at mag10 (suite)"] == "not measured"  # no po4ao runs here


def test_a_claim_not_measured_names_the_runs_it_lacks_and_why():
    t = _tables()
    t["strehl"] = [r for r in t["strehl"] if r["controller"] != "pets"]
    t["paired"] = [r for r in t["paired"] if r["controller"] != "pets"]
    t["not_run"] = [{"scenario": "mag0", "controller": "pets", "seeds": "0-2", "runs": 3, "reason": "needs a GPU"}]
    claims = {c["claim"]: c for c in check_claims(t)}
    beats = claims["pets beats the integrator at mag0"]
    assert beats["status"] == "not measured" and beats["detail"] == "pets at mag0: needs a GPU"
    assert claims["pets is close to the theoretical limit at mag0"]["detail"] == "pets at mag0: needs a GPU"
    mr = claims["under 28 % MR pets beats the integrator without MR"]["detail"]
    assert mr == "pets at mag0-mr28: no runs"  # the integrator at mag0 has its runs: only pets is named


def test_a_claim_holds_only_when_the_paired_interval_is_above_zero():
    close = _paired_rows((("integrator", 0.80), ("lqg", 0.801), ("eof", 0.83), ("pets", 0.5), ("theoretical", 0.86)))
    t = {**_tables(), "paired": close}
    claims = {c["claim"]: c for c in check_claims(t)}
    lqg = claims["lqg beats the integrator at mag0 (suite)"]
    assert lqg["status"] == "fails" and "paired difference 0.001" in lqg["detail"]  # +0.001 ± 0.004: not shown
    assert claims["eof beats the integrator at mag0 (suite)"]["status"] == "holds"
    one = [{**r, "seeds": 1, "delta_lo": None, "delta_hi": None} for r in _paired_rows()]
    assert {c["claim"]: c["status"] for c in check_claims({**t, "paired": one})}[
        "eof beats the integrator at mag0 (suite)"] == "fails"  # one seed: no interval, no claim
    assert {c["claim"]: c["status"] for c in check_claims({**t, "paired": []})}[
        "eof beats the integrator at mag0 (suite)"] == "not measured"


def test_compare_passes_on_itself_and_catches_changes():
    ref = _tables()
    assert all(r["verdict"] in ("ok", "not reproduced") for r in compare(ref, ref))
    new = copy.deepcopy(ref)
    row = next(r for r in new["strehl"] if (r["scenario"], r["controller"]) == ("mag0", "lqg"))
    row["strehl_mean"] = 0.79  # below the integrator: the number and the claim both regress
    new["paired"] = _paired_rows(tuple((c, 0.79 if c == "lqg" else m) for c, m in MEANS))
    new["claims"] = check_claims(new)
    new["contrast"][0]["contrast_8_11"] = 4e-3  # ten times brighter
    bad = {r["what"]: r["verdict"] for r in compare(ref, new) if r["verdict"] != "ok"}
    assert bad["Strehl mag0/lqg"] == "REGRESSED"
    assert bad["claim: lqg beats the integrator at mag0 (suite)"] == "REGRESSED"
    assert bad["contrast 8–11 λ/D mag0/integrator"] == "REGRESSED"
    assert bad["claim: pets beats the integrator at mag0"] == "not reproduced"
    text = format_diff(compare(ref, new))
    assert text.splitlines()[2].startswith("REGRESSED")
    gone = new["strehl"].pop(0)
    verdicts = {r["what"]: r["verdict"] for r in compare(ref, new)}
    assert verdicts[f"Strehl {gone['scenario']}/{gone['controller']}"] == "REGRESSED (missing)"


def test_regress_lists_the_moved_metrics_alone_after_the_table(monkeypatch, capsys):
    """A CI log shows its last lines: the regressed rows come again there, and nothing else."""
    import suite.report as report
    from suite import cli
    moved = read_tables(REFERENCE)
    row = next(r for r in moved["strehl"] if (r["scenario"], r["controller"]) == ("mag0", "eof"))
    row["strehl_mean"] = row["strehl_lo"] - 0.05
    monkeypatch.setattr(report, "make_tables", lambda *a, **k: moved)
    assert cli.main(["report", "regress", "--profile", "ci"]) == 1
    tail = capsys.readouterr().out.splitlines()[-4:]
    assert tail[-2].startswith("REGRESSED") and "Strehl mag0/eof" in tail[-2]
    assert tail[-1] == "regress (ci): FAILED: a metric moved past its tolerance"
    assert sum(line.startswith("REGRESSED") for line in tail) == 1


def test_tables_round_trip_through_csv(tmp_path):
    t = _tables()
    write_tables({k: v for k, v in t.items() if k != "claims"}, tmp_path, "ci", "test")
    back = read_tables(tmp_path)
    assert back["strehl"] == t["strehl"] and back["claims"] == t["claims"]
    assert back["learning"][0]["frames_to_pass_integrator"] is None
    assert (tmp_path / "summary.md").read_text().startswith("# Result tables, `ci` profile")


def test_regress_catches_the_integrator_at_half_its_tuned_gain(tmp_path):
    """The committed ci references against real runs of a deliberately degraded integrator."""
    from scenarios import load_scenario
    from suite.tuning import tuned_value
    reference = read_tables(REFERENCE)
    gain = tuned_value(load_scenario("mag0", "ci"), "integrator", progress=False)["best"]
    store = RunStore(tmp_path)
    ref_row = next(r for r in reference["strehl"] if (r["scenario"], r["controller"]) == ("mag0", "integrator"))
    runs = {("mag0", "integrator"): [store.get(RunSpec("mag0", "integrator", "ci", seed, settings={"gain": gain / 2}),
                                               progress=False) for seed in range(ref_row["seeds"])]}
    new = copy.deepcopy(reference)
    new["strehl"] = [r for r in reference["strehl"] if (r["scenario"], r["controller"]) != ("mag0", "integrator")]
    new["strehl"] += build_tables(runs)["strehl"]
    verdicts = {r["what"]: r["verdict"] for r in compare(reference, new)}
    assert verdicts["Strehl mag0/integrator"] == "REGRESSED"


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory):
    """Short real runs: enough for every figure to have something to draw."""
    store = RunStore(tmp_path_factory.mktemp("figstore"))
    over = ("protocol.episodes=2", "protocol.episode_frames=50")
    runs = {}
    for scen in ("mag0", "mag9", "mag10", "mag0-mr14", "mag0-mr28"):
        for ctrl, settings in (("integrator", {"gain": 0.4}), ("eof", {"gain": 0.5, "integrator_gain": 0.4}),
                               ("theoretical", {})):
            runs[(scen, ctrl)] = [store.get(RunSpec(scen, ctrl, "ci", 0, over, settings, frames=60), progress=False)]
    return runs


@pytest.mark.parametrize("figure", sorted(FIGURE_FILES))
def test_every_figure_draws(figure, short_runs, tmp_path):
    path = draw(figure, short_runs, "ci", tmp_path)
    assert path.name == FIGURE_FILES[figure] and path.stat().st_size > 20_000


def test_fig4_draws_no_line_across_a_magnitude_without_runs():
    from suite.report.figures import fig4
    runs = {("mag0", "lqg"): [_Run(k, 0.82 + 0.01 * k) for k in range(3)],
            ("mag10", "lqg"): [_Run(k, 0.74 + 0.01 * k) for k in range(3)]}  # no mag9 runs
    fig = fig4(runs, "paper")
    (bars,) = [c for c in fig.axes[0].containers if c.get_label() == "lqg"]
    x, y = bars.lines[0].get_data()
    assert list(x) == [0, 9, 10] and np.isnan(y[1])  # the segment 0 → 10 is broken at 9
    assert y[0] == pytest.approx(0.83) and y[2] == pytest.approx(0.75)


def test_regress_runs_computes_only_the_named_controllers_runs(monkeypatch, tmp_path):
    import suite.report as report
    from suite.errors import AobenchError
    from suite.report.plan import regress_specs
    asked = []
    monkeypatch.setattr(report, "ensure", lambda specs, store, jobs, progress: asked.extend(specs) or {})
    failed = report.regress_runs("ci", ["pets"], store=RunStore(tmp_path))
    assert asked and {sp.controller for sp in asked} == {"pets"}
    assert asked == [sp for sp in regress_specs("ci") if sp.controller == "pets"]
    assert failed == len(asked)  # ensure returned no run: every one counts as failed
    asked.clear()
    report.regress_runs("ci", None, store=RunStore(tmp_path))
    assert asked == regress_specs("ci")
    asked.clear()
    report.regress_runs("ci", None, ["pets"], RunStore(tmp_path))
    assert asked == [sp for sp in regress_specs("ci") if sp.controller != "pets"]
    with pytest.raises(AobenchError, match="unknown controller 'pid'"):
        report.regress_runs("ci", None, ["pid"], RunStore(tmp_path))
    with pytest.raises(AobenchError, match="no runs left"):
        report.regress_runs("ci", ["pets"], ["pets"], RunStore(tmp_path))


def test_a_variant_row_is_its_own_row_and_the_runs_of_the_same_command_line(monkeypatch):
    from suite.cli import _split_set
    from suite.errors import AobenchError
    from suite.report import plan
    from suite.sweep import SweepReport
    linear = [sp for sp in plan.table_specs("ci") if sp.settings]
    assert {(sp.scenario, sp.controller, sp.seed) for sp in linear} == {
        (s, "pets", k) for s in plan.SCENARIOS for k in range(3)}
    assert not any(sp.settings for sp in plan.regress_specs("ci") + plan.table_specs("paper"))
    # `aobench sweep ... --set 'controller.model="linear"'` computes the very runs the row reads
    assert linear[0].key() == RunSpec(linear[0].scenario, "pets", "ci", linear[0].seed,
                                      settings=_split_set(['controller.model="linear"'])[1]).key()
    default = RunSpec(linear[0].scenario, "pets", "ci", linear[0].seed)
    assert default.key() != linear[0].key()
    assert (row_name(default), row_name(linear[0])) == ("pets", "pets[model=linear]")
    # `aobench compare pets 'pets[model=linear]'` (and run, sweep) name the same runs
    assert parse_row_name("pets[model=linear]") == ("pets", linear[0].settings)
    assert parse_row_name("pets") == ("pets", {})
    assert parse_row_name("pets[init_std_m=1.2e-6,model=linear]") == ("pets", {"init_std_m": 1.2e-6, "model": "linear"})
    kernel = RunSpec("mag0", "pets", settings={"cpu_kernel": True, "init_std_m": 1.2e-6})
    assert row_name(kernel) == "pets[cpu_kernel=true,init_std_m=1.2e-06]"
    assert parse_row_name(row_name(kernel)) == ("pets", kernel.settings)  # the name `aobench runs` prints reads back
    assert parse_row_name("pets[model=linear]", {"epochs": 5}) == ("pets", {"epochs": 5, "model": "linear"})
    assert parse_row_name("pets[model=linear]", {"model": "linear"}) == ("pets", {"model": "linear"})
    with pytest.raises(AobenchError, match="give model two values"):
        parse_row_name("pets[model=linear]", {"model": "network"})
    with pytest.raises(AobenchError, match="expected CONTROLLER"):
        parse_row_name("pets[model=linear")
    assert [sp.key() for sp in expand([linear[0].scenario], ["pets[model=linear]"], [linear[0].seed])] == [linear[0].key()]

    class Everything:  # a store that has every run; a run "loads" as its key
        root = "unused"
        has = staticmethod(lambda sp: True)
        load = staticmethod(lambda key: key)

    monkeypatch.setattr(plan, "sweep", lambda *a, **k: SweepReport())
    runs = plan.ensure([default, linear[0]], Everything(), progress=False)
    assert runs == {(default.scenario, "pets"): [default.key()],
                    (default.scenario, "pets[model=linear]"): [linear[0].key()]}  # never one mean


class _Stored:
    """A store that holds exactly the given keys."""

    def __init__(self, *specs):
        self.keys = {sp.key() for sp in specs}

    def has(self, sp):
        return sp.key() in self.keys

    def stored_threads(self, sp):
        import dataclasses
        return [t for t in range(1, 5) if t != sp.threads and dataclasses.replace(sp, threads=t).key() in self.keys]


def test_a_gpu_run_runs_on_cuda_reads_a_stored_run_or_is_listed_as_needing_a_gpu():
    import dataclasses

    from suite.report.plan import NEEDS_GPU, NOT_RUN_YET, available
    pets = RunSpec("mag0", "pets", "paper", 0)
    on_gpu = dataclasses.replace(pets, device="cuda")
    integ = RunSpec("mag0", "integrator", "paper", 0)
    assert available([pets, integ], _Stored(), cuda=False) == ([integ], [(on_gpu, NEEDS_GPU)])
    assert available([pets], _Stored(), cuda=True) == ([on_gpu], [])
    assert available([pets], _Stored(pets), cuda=False) == ([pets], [])  # a CPU run made by hand
    assert available([pets], _Stored(pets, on_gpu), cuda=False) == ([on_gpu], [])  # the GPU's first
    ci = RunSpec("mag0", "pets", "ci", 0)
    assert available([ci], _Stored(), cuda=False) == ([ci], [])  # only GPU_RUNS' profiles
    assert available([integ, ci], _Stored(ci), stored_only=True, cuda=False) == ([ci], [(integ, NOT_RUN_YET)])


def test_the_tables_list_what_they_leave_out(monkeypatch, tmp_path):
    import suite.report as report
    from suite.report.plan import not_run_rows
    specs = [RunSpec(s, "pets", "paper", k) for s in ("mag0", "mag9") for k in (0, 1, 2)]
    specs += [RunSpec("mag0", "integrator", "paper", k) for k in (0, 3)]
    monkeypatch.setattr(report, "ensure", lambda specs, store, jobs, progress: {})
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)
    t = report.make_tables("paper", tmp_path, _Stored(), specs=specs, stored_only=True, progress=False)
    rows = {(r["scenario"], r["controller"]): (r["seeds"], r["runs"], r["reason"]) for r in t["not_run"]}
    assert rows == {("mag0", "pets"): ("0-2", 3, "needs a GPU"), ("mag9", "pets"): ("0-2", 3, "needs a GPU"),
                    ("mag0", "integrator"): ("0,3", 2, "not run yet (--stored-only)")}
    assert "| mag0 | pets | 0-2 | 3 | needs a GPU |" in (tmp_path / "summary.md").read_text()
    assert (tmp_path / "not_run.csv").read_text().count("\n") == 4
    assert not_run_rows([]) == []


def test_a_run_stored_at_another_thread_count_stands_in_and_is_listed(monkeypatch, tmp_path):
    import dataclasses

    import suite.report as report
    from suite.report.plan import available
    pets = RunSpec("mag0", "pets", "quick", 0)
    two = dataclasses.replace(pets, threads=2)
    integ = RunSpec("mag0", "integrator", "quick", 0)
    store = _Stored(two, integ)
    assert available([pets, integ], store, stored_only=True) == ([two, integ], [])
    assert available([pets], store, stored_only=True, stand_ins=False) == ([], [(pets, "not run yet (--stored-only)")])
    assert available([pets], _Stored(pets, two), stored_only=True) == ([pets], [])  # the asked run first
    paper = RunSpec("mag0", "pets", "paper", 0)  # a GPU run made by hand on 2 CPU threads
    assert available([paper], _Stored(dataclasses.replace(paper, threads=2)), cuda=False) == \
        ([dataclasses.replace(paper, threads=2)], [])
    monkeypatch.setattr(report, "ensure", lambda specs, store, jobs, progress: {})
    t = report.make_tables("quick", tmp_path, store, specs=[pets, integ], stored_only=True, progress=False)
    assert t["stand_in"] == [{"scenario": "mag0", "controller": "pets", "seed": 0, "threads": 2}]
    assert "| mag0 | pets | 0 | 2 |" in (tmp_path / "summary.md").read_text()
    t = report.make_tables("quick", tmp_path, store, specs=[integ], stored_only=True, progress=False)
    assert "stand_in" not in t
    # aobench compare reads it too, and says so
    from types import SimpleNamespace

    from suite.report import plan
    from suite.report.comparison import compare_controllers, format_comparison
    from suite.sweep import SweepReport
    strehl = {two.key(): 0.815, integ.key(): 0.808}
    store.root = "unused"
    store.load = lambda key: SimpleNamespace(summary={"seed": 0, "strehl_h": strehl[key], "residual_rms_nm": 90.0,
                                                      "latency_ms_p50": 1.0})
    monkeypatch.setattr(plan, "sweep", lambda *a, **k: SweepReport())
    result = compare_controllers(["integrator", "pets"], ["mag0"], [0], "quick", store, progress=False)
    assert [r["strehl_h"] for r in result["rows"]] == [0.808, 0.815]
    assert "(mag0 pets seed 0: the stored 2-thread run)" in format_comparison(result)


def test_profiles_side_by_side_read_the_tables_in_the_papers_order(tmp_path, capsys):
    from suite.cli import main
    from suite.errors import AobenchError
    from suite.report.profiles import profiles_table
    head = "scenario,controller,seeds,strehl_mean\n"
    (tmp_path / "ci").mkdir()
    (tmp_path / "paper").mkdir()
    (tmp_path / "ci" / "strehl.csv").write_text(head + "mag10,theoretical,3,0.864\nmag10,lqg,3,0.769\n"
                                               "mag9,integrator,3,0.798\nmag0-mr14,lqg,3,0.844\n")
    (tmp_path / "paper" / "strehl.csv").write_text(head + "mag10,lqg,2,0.741\n")
    (tmp_path / "paper" / "not_run.csv").write_text("scenario,controller,seeds,runs,reason\n"
                                                   "mag10,lqg,2-4,3,not run yet (--stored-only)\n"
                                                   "mag9,integrator,0-4,5,needs a GPU\n")
    rows = profiles_table(root=tmp_path)
    # misregistration, then magnitude (not the file names' order: mag10 < mag9); the integrator first
    assert [(r["scenario"], r["controller"]) for r in rows] == [
        ("mag9", "integrator"), ("mag10", "lqg"), ("mag10", "theoretical"), ("mag0-mr14", "lqg")]
    assert [r["`paper` Strehl (seeds)"] for r in rows] == [
        "needs a GPU", "0.741 (2; the rest not run yet)", "not planned", "not planned"]
    assert rows[1]["`ci` Strehl (seeds)"] == "0.769 (3)"
    with pytest.raises(AobenchError, match="no tables in .*quick"):
        profiles_table(("ci", "quick"), root=tmp_path)
    assert main(["report", "profiles", "--out", str(tmp_path)]) == 2
    assert "--out does not apply" in capsys.readouterr().err
    assert main(["report", "profiles"]) == 0  # the committed tables
    out = capsys.readouterr().out
    assert "| mag0 | integrator |" in out and "`paper` Strehl (seeds)" in out


def test_the_strehl_tolerance_is_the_measured_spread_across_instruction_sets():
    from suite.report.regress import STREHL_RESOLUTION, strehl_tolerances
    both = {"stable_a": True, "stable_b": True}
    rows = [{"controller": "lqg", "delta": 0.0, **both}, {"controller": "po4ao", "delta": -3.7e-4, **both},
            {"controller": "po4ao", "delta": 1e-4, **both},
            {"controller": "po4ao", "delta": 0.72, "stable_a": False, "stable_b": True}]  # a flip: no tolerance
    tol = strehl_tolerances(rows)
    assert tol == {"lqg": STREHL_RESOLUTION, "po4ao": 3.7e-4, None: 3.7e-4}
    ref = _tables()
    new = copy.deepcopy(ref)
    row = next(r for r in new["strehl"] if (r["scenario"], r["controller"]) == ("mag0", "lqg"))
    ref_row = next(r for r in ref["strehl"] if (r["scenario"], r["controller"]) == ("mag0", "lqg"))
    row["strehl_mean"] = ref_row["strehl_hi"] + 2 * STREHL_RESOLUTION  # past lqg's tolerance, inside po4ao's
    verdicts = {r["what"]: r["verdict"] for r in compare(ref, new, tol)}
    assert verdicts["Strehl mag0/lqg"] == "improved"
    assert {r["what"]: r["verdict"] for r in compare(ref, new, {**tol, "lqg": 3.7e-4})}["Strehl mag0/lqg"] == "ok"

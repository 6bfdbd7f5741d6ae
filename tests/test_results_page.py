"""The result numbers a reader sees have one writer: ``aobench report results`` writes
docs/RESULTS.md and the README's regions from the committed tables and archive, and the
committed pages are exactly what it writes (suite/report/results.py)."""

import shutil
from pathlib import Path

import pytest

from suite.errors import AobenchError
from suite.report import results
from suite.report.tables import read_table

ROOT = Path(__file__).resolve().parent.parent


def test_the_committed_results_page_and_readme_are_what_the_command_writes(monkeypatch):
    monkeypatch.chdir(ROOT)
    changed = results.write_results(write=False)
    assert not any(changed.values()), (
        f"{', '.join(str(p) for p, c in changed.items() if c)} differ from what `aobench report results` writes: "
        "run it (make results) and commit the pages")


def test_every_strehl_row_of_every_profile_is_on_the_page_with_its_interval():
    page = results.results_page(ROOT / "results/tables")
    for profile in results.PROFILES:
        path = ROOT / "results/tables" / profile / "strehl.csv"
        if not path.is_file():
            continue
        assert f"## `{profile}` profile" in page
        for r in read_table(path):
            cell = f"{r['strehl_mean']:.4f}" + ("" if r["strehl_lo"] is None else f" [{r['strehl_lo']:.4f}, "
                                                                                   f"{r['strehl_hi']:.4f}]")
            assert f"| {r['scenario']} | {r['controller']} | {r['seeds']} | {cell} |" in page


def test_an_edited_table_number_changes_the_page_and_a_stale_row_is_marked(tmp_path):
    tables = tmp_path / "tables"
    shutil.copytree(ROOT / "results/tables/paper", tables / "paper")
    before = results.results_page(tables)
    assert "stale" not in before.split("## `paper` profile")[1].split("###")[0].replace("report check", "")
    strehl = tables / "paper" / "strehl.csv"
    text = strehl.read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("mag0,lqg,"))
    strehl.write_text(text.replace(row, row.replace(row.split(",")[-2], "000000000000")))  # another code version
    after = results.results_page(tables)
    assert after != before and "**1 of 25 rows are stale**" in after
    assert "| mag0 | lqg | 5 |" in after and after.split("| mag0 | lqg | 5 |")[1].split("\n")[0].endswith("| stale |")


def test_a_readme_without_its_regions_is_one_clear_error():
    with pytest.raises(AobenchError, match=r"README.md has no region demo, results"):
        results.render_readme("# no regions here\n", {"demo": "", "results": ""})


def test_a_row_whose_runs_are_not_stored_keeps_the_written_row_under_its_old_code(tmp_path):
    from suite.report.tables import csv_text, keep_stale_rows
    old = [{"scenario": "mag0", "controller": "pets", "seeds": 3, "strehl_mean": 0.8486},  # predates code_version
           {"scenario": "mag0", "controller": "lqg", "seeds": 3, "strehl_mean": 0.8463}]
    (tmp_path / "strehl.csv").write_text(csv_text(old))
    new = {"strehl": [{"scenario": "mag0", "controller": "lqg", "seeds": 3, "strehl_mean": 0.8461,
                       "code_version": "fe50a33188e5"}],
           "not_run": [{"scenario": "mag0", "controller": "pets", "seeds": "0-2", "runs": 3, "reason": "not run yet"}]}
    merged = keep_stale_rows(new, tmp_path)
    assert [(r["controller"], r["strehl_mean"], r.get("code_version")) for r in merged["strehl"]] == [
        ("lqg", 0.8461, "fe50a33188e5"), ("pets", 0.8486, None)]
    assert merged["not_run"] == []
    text = csv_text(merged["strehl"])  # the kept row has the new columns, empty
    assert text.splitlines()[0] == "scenario,controller,seeds,strehl_mean,code_version" and text.endswith(",pets,3,0.8486,\n")
    from suite.report.check import UNRECORDED, row_status
    assert row_status(merged["strehl"][1]) == UNRECORDED and row_status(merged["strehl"][0]) is None  # lqg: today's code


def test_the_isa_spread_is_shown_beside_the_seed_interval(tmp_path):
    from suite.report.tables import csv_text
    from suite.version import code_version
    folder = tmp_path / "tables" / "ci"
    folder.mkdir(parents=True)
    strehl = {"scenario": "mag10", "controller": "po4ao", "seeds": 3, "strehl_mean": 0.74, "strehl_lo": 0.731,
              "strehl_hi": 0.7459, "interval": "rough (n < 5)", "code_version": code_version("po4ao")}
    spread = {"scenario": "mag10", "controller": "po4ao", "seed": 1, "key": "k", "torch_isa_a": "avx512",
              "strehl_a": 0.74, "torch_isa_b": "avx2", "strehl_b": 0.0012, "delta": -0.7388,
              "residual_bits_equal": False, "residual_max_relative": 40.0, "stable_a": True, "stable_b": False,
              "cpu": "a CPU", "code_version": code_version("po4ao")}
    (folder / "strehl.csv").write_text(csv_text([strehl]))
    (folder / "isa_spread.csv").write_text(csv_text([spread]))
    page = results.results_page(tmp_path / "tables")
    assert "### One key on two instruction sets, `ci`" in page
    assert "the largest Strehl difference is 0.0e+00" in page  # the runaway is a flip, not a spread
    assert "**po4ao at mag10, seed 1, is stable on one instruction set and runs away on the other (avx2)**" in page
    assert "| mag10 | po4ao | 1 | 0.740000 | 0.001200 | -7.4e-01 | differs, up to 40.0 relative | False | 0.0149 (3 seeds) |" in page

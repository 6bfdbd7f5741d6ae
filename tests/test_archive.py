"""The run archive: stored runs kept in git come back, exactly, into a fresh store."""

from dataclasses import replace
import json
from pathlib import Path
import shutil

import numpy as np
import pytest

import suite.archive
import suite.runner
from suite.archive import archive_run, archive_runs, archived
from suite.run_folder import config_key
from suite.cli import main
from suite.store import RunSpec, RunStore

SPEC = RunSpec("mag0", "integrator", "ci", seed=0, settings={"gain": 0.4}, frames=60)


@pytest.fixture
def stored(tmp_path):
    return RunStore(tmp_path / "store", archive=None).get(SPEC, progress=False)


def test_an_archived_run_comes_back_into_an_empty_store_bit_for_bit(tmp_path, stored, monkeypatch):
    assert archive_run(stored, tmp_path / "archive") and not archive_run(stored, tmp_path / "archive")
    folder = tmp_path / "archive" / "ci" / stored.key
    assert {p.name for p in folder.iterdir()} == {"config.json", "summary.json", "learning.json", "contrast.npy",
                                                 "frames.npz"}  # no telemetry
    monkeypatch.setattr(suite.runner, "run", lambda *a, **k: pytest.fail("a restored run is computed again"))
    fresh = RunStore(tmp_path / "fresh", archive=tmp_path / "archive")
    assert fresh.restored == [stored.key] and [r["key"] for r in fresh.query()] == [stored.key]
    again = fresh.get(SPEC, progress=False)
    assert again.reused and again.summary == stored.summary and again.config == stored.config
    assert again.frames.keys() == stored.frames.keys()
    for name, column in stored.frames.items():
        assert again.frames[name].dtype == column.dtype and np.array_equal(again.frames[name], column)
    assert np.array_equal(again.contrast, stored.contrast) and again.learning_curve == stored.learning_curve
    assert RunStore(tmp_path / "fresh", archive=tmp_path / "archive").restored == []  # once


def test_the_key_of_a_stored_config_is_the_specs_key(stored):
    assert config_key(json.loads((stored.path / "config.json").read_text())) == stored.key == SPEC.key()


def test_a_damaged_or_edited_archived_run_is_skipped_with_one_warning(tmp_path, stored, capsys):
    root = tmp_path / "archive"
    archive_run(stored, root)
    edited = root / "ci" / ("0" * 16)
    shutil.copytree(root / "ci" / stored.key, edited)  # a copy under another name: its config hashes elsewhere
    half = root / "ci" / ("1" * 16)
    half.mkdir()
    (half / "config.json").write_text("{}")
    store = RunStore(tmp_path / "fresh", archive=root)
    assert store.restored == [stored.key]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "hashes to" in err[0] and "missing" in err[1]
    assert err[2] == f"aobench: restored 1 run(s) from the archive {root} into the store {tmp_path / 'fresh'}"
    assert list(archived(root)) == [stored.key]


def test_only_a_run_a_table_can_plan_is_archived_as_it_finishes(tmp_path):
    planned = RunSpec("mag0", "lqg", "quick", seed=3, settings={"gain": 0.4})
    assert suite.archive.archived_automatically(planned.config())
    assert suite.archive.archived_automatically(replace(planned, profile="paper").config())
    assert not suite.archive.archived_automatically(replace(planned, frames=100).config())
    assert not suite.archive.archived_automatically(replace(planned, overrides=("plant.delay_frames=1",)).config())
    # a scenario file named like a registered scenario, with other content
    mine = tmp_path / "mag0.toml"
    mine.write_text((Path(suite.archive.__file__).parents[1] / "scenarios" / "mag0.toml").read_text()
                    .replace("magnitude = 0.0", "magnitude = 1.0"))
    assert "magnitude = 1.0" in mine.read_text()
    assert not suite.archive.archived_automatically(replace(planned, scenario_file=str(mine)).config())


def test_a_run_of_an_archived_profile_is_archived_as_it_finishes_others_are_not(tmp_path, monkeypatch):
    # SPEC is short (--frames), which the store does not archive by itself: here every run of the profile is
    monkeypatch.setattr(suite.archive, "archived_automatically", lambda c: c["profile"] in suite.archive.ARCHIVED_PROFILES)
    root = tmp_path / "archive"
    store = RunStore(tmp_path / "store", archive=root)
    monkeypatch.setattr(suite.archive, "ARCHIVED_PROFILES", ("paper",))
    store.get(SPEC, progress=False)
    assert not root.exists()
    monkeypatch.setattr(suite.archive, "ARCHIVED_PROFILES", ("ci",))  # a paper-size run takes too long here
    run = store.get(replace(SPEC, seed=1), progress=False)
    assert list(archived(root)) == [run.key] and (root / "ci" / run.key).is_dir()
    shutil.rmtree(root)
    store.get(replace(SPEC, seed=1), progress=False)  # reused, and archived again where the archive lost it
    assert list(archived(root)) == [run.key]


def test_an_unwritable_archive_warns_and_the_run_is_still_stored(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(suite.archive, "archived_automatically", lambda c: True)
    (tmp_path / "archive").write_text("a file")
    run = RunStore(tmp_path / "store", archive=tmp_path / "archive").get(SPEC, progress=False)
    assert run.path.is_dir()
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"aobench: warning: run {run.key} is stored but not archived: --archive {tmp_path / 'archive'}: "
                   "is a file, not a folder"]


def test_archive_cli_copies_the_filtered_runs(tmp_path, stored, capsys):
    store, root = str(tmp_path / "store"), str(tmp_path / "archive")
    assert main(["archive", "--profile", "paper", "--store", store, "--archive", root]) == 0
    assert "archived 0 run(s)" in capsys.readouterr().out
    assert main(["archive", "--profile", "ci", "--store", store, "--archive", root, "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"archive": root, "added": 1, "already_there": 0}
    assert archive_runs(RunStore(store, archive=None), tmp_path / "archive") == (0, 1)


def test_archive_cli_into_a_file_is_one_error_line(tmp_path, stored, capsys):
    (tmp_path / "afile").write_text("")
    assert main(["archive", "--store", str(tmp_path / "store"), "--archive", str(tmp_path / "afile")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file, not a folder" in err[0]


def test_the_committed_paper_tables_are_what_the_archived_runs_give():
    """Each row of results/tables/paper/strehl.csv whose seeds the archive holds, as runs the
    current code would reuse, has their mean Strehl: the committed numbers reproduce from a clone."""
    import csv
    from pathlib import Path
    repo = Path(__file__).resolve().parents[1]
    runs = {}
    for key, path in archived(repo / "results" / "archive").items():
        cfg = json.loads((path / "config.json").read_text())
        if cfg["profile"] != "paper" or cfg["settings"] or cfg["realtime"] != "off" or cfg["frames"] is not None:
            continue
        spec = RunSpec(cfg["scenario_name"], cfg["controller"], "paper", cfg["seed"], threads=cfg["threads"])
        if spec.key() == key:  # else a run of older code, which the tables no longer read
            strehl = json.loads((path / "summary.json").read_text())["strehl_h"]
            runs.setdefault((spec.scenario, spec.controller), {})[spec.seed] = strehl[0] if isinstance(strehl, list) else strehl
    with open(repo / "results" / "tables" / "paper" / "strehl.csv") as f:
        rows = [r for r in csv.DictReader(f) if set(runs.get((r["scenario"], r["controller"]), {})) ==
                set(range(int(r["seeds"])))]
    if not rows:
        pytest.skip("no row of the paper tables has all its runs archived at this code")
    for r in rows:
        seeds = runs[(r["scenario"], r["controller"])]
        assert round(float(np.mean(list(seeds.values()))), 4) == pytest.approx(float(r["strehl_mean"]), abs=1e-12), r

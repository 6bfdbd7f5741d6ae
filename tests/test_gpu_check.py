"""``make gpu-check`` (suite/tools/gpu_check.py): parts in their own processes, a status each."""

import torch

from suite.tools import gpu_check


def test_the_gpu_check_reports_each_part_passed_failed_or_stopped(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert gpu_check.main(["--out", str(tmp_path)]) == 2  # no CUDA: one line, nothing run
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no CUDA device" in err and not (tmp_path / "summary.md").exists()

    monkeypatch.setenv("AOBENCH_TEST_DEVICE", "cpu")  # tests/test_cuda.py on the CPU
    monkeypatch.setattr(gpu_check, "PARTS", {
        "tests": (gpu_check.PARTS["tests"][0] + ["-k", "moments"], 120),
        "fails": (["json.tool", str(tmp_path / "missing.json")], 60),
        "long": (["timeit", "-n", "1", "import time; time.sleep(30)"], 2),
    })
    assert gpu_check.main(["--out", str(tmp_path), "--allow-cpu"]) == 1
    summary = (tmp_path / "summary.md").read_text()
    assert "| tests | passed |" in summary
    assert "| fails | failed (exit 2) |" in summary  # json.tool: no such file
    assert "| long | stopped at its 2 s limit |" in summary
    assert "1 passed" in (tmp_path / "tests.log").read_text()

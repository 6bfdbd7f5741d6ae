"""docs/examples/*.ipynb run as a user would run them: every code cell in order, one namespace.

The cells run in a fresh interpreter (``exec`` of each cell's source, matplotlib's Agg
backend) rather than through a Jupyter kernel, so the test needs no Jupyter install; a
notebook that uses IPython magics would fail here on purpose.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parent.parent / "docs" / "examples").glob("*.ipynb"))

_RUNNER = """
import json, sys
nb = json.load(open(sys.argv[1]))
ns = {"__name__": "__main__"}
for i, cell in enumerate(c for c in nb["cells"] if c["cell_type"] == "code"):
    exec(compile("".join(cell["source"]), f"{sys.argv[1]} code cell {i}", "exec"), ns)
"""


@pytest.mark.parametrize("notebook", EXAMPLES, ids=lambda p: p.name)
def test_the_example_notebook_runs_and_draws_its_figures(notebook, tmp_path):
    nb = json.loads(notebook.read_text())
    assert nb["nbformat"] == 4 and all(c["cell_type"] in ("code", "markdown") for c in nb["cells"])
    assert all(not c.get("outputs") for c in nb["cells"] if c["cell_type"] == "code")  # committed without outputs
    r = subprocess.run([sys.executable, "-c", _RUNNER, str(notebook)], cwd=tmp_path, capture_output=True, text=True,
                       env={**os.environ, "MPLBACKEND": "Agg"}, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "lqg − integrator" in r.stdout
    for png in ("learning_curve.png", "contrast_map.png"):
        assert (tmp_path / png).stat().st_size > 5000

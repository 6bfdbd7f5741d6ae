"""The docs say what the code does: every controller setting has a row in
docs/CONTROLLERS.md with its default as the code has it."""

import re
import tomllib
from pathlib import Path

import pytest

from controllers.base import registry
from suite.settings import defaults

DOC = (Path(__file__).resolve().parent.parent / "docs" / "CONTROLLERS.md").read_text()


def _rows(heading: str) -> dict:
    """{setting: default cell} of the table under the ``## <heading>…`` section."""
    section = next(p for p in re.split(r"^## ", DOC, flags=re.M) if p.startswith(heading))
    rows = {}
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \| ([^|]*) \|", line)
        if m:
            rows[m.group(1)] = m.group(2).strip()
    return rows


@pytest.mark.parametrize("name", ["integrator", "theoretical", "lqg", "eof", "pets"])
def test_every_setting_is_documented_with_its_default(name):
    cls = registry()[name]
    rows = _rows(f"`{name}` (")
    if name in ("lqg", "eof"):
        rows |= _rows("`lqg` and `eof`: the shared frame")
    for key, value in defaults(cls).items():
        assert key in rows, f"docs/CONTROLLERS.md: no row for {name}.{key}"
        assert tomllib.loads(f"v = {rows[key]}")["v"] == pytest.approx(value), f"{name}.{key}: {rows[key]} ≠ {value}"

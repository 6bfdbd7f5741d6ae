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


@pytest.mark.parametrize("name", ["integrator", "theoretical", "lqg", "eof", "pets", "po4ao"])
def test_every_setting_is_documented_with_its_default(name):
    cls = registry()[name]
    rows = _rows(f"`{name}` (")
    if name in ("lqg", "eof"):
        rows |= _rows("`lqg` and `eof`: the shared frame")
    for key, value in defaults(cls).items():
        assert key in rows, f"docs/CONTROLLERS.md: no row for {name}.{key}"
        assert tomllib.loads(f"v = {rows[key]}")["v"] == pytest.approx(value), f"{name}.{key}: {rows[key]} ≠ {value}"


def _aobench_lines(text: str) -> list[str]:
    """Every ``aobench …`` command of a markdown text: lines of code blocks and inline code."""
    lines = []
    for block in re.findall(r"```(?:bash|sh|console)?\n(.*?)```", text, flags=re.S):
        lines += [ln.split(" #")[0].strip().lstrip("$ ") for ln in block.replace("\\\n", " ").splitlines()]
    lines += re.findall(r"`(aobench [^`]+)`", text)
    return [ln for ln in lines if ln.startswith("aobench ")]


@pytest.mark.parametrize("doc", ["README.md", "docs/RUNS.md", "docs/TELEMETRY.md", "docs/REPORTING.md",
                                 "docs/ADDING_A_CONTROLLER.md"])
def test_every_aobench_command_line_in_the_docs_parses(doc):
    import shlex
    from suite.cli import build_parser
    lines = _aobench_lines((Path(__file__).resolve().parent.parent / doc).read_text())
    if doc == "README.md":
        assert len(lines) >= 5
    parser = build_parser()
    for line in lines:
        synopsis = re.sub(r"[\[\]]", "", line.replace("...", "").replace("…", ""))  # [--opt X]: an optional part
        synopsis = re.sub(r"\b[A-Z]\b", "1", synopsis)  # N, K, P: a placeholder value
        synopsis = re.sub(r"(\S+?)\|\S+", r"\1", synopsis)  # cpu|cuda: the first choice
        words = [w for w in shlex.split(synopsis) if w not in ("|", "head")]
        if words[1:] == ["--version"]:
            with pytest.raises(SystemExit) as exit_:
                parser.parse_args(["--version"])
            assert exit_.value.code == 0
            continue
        if len(words) == 2:  # `aobench run` in a sentence names a command
            assert words[1] in parser._subparsers._group_actions[0].choices, f"{doc}: `{line}`: no such command"
            continue
        try:
            parser.parse_args(words[1:])
        except SystemExit:
            pytest.fail(f"{doc}: `{line}` does not parse with aobench's argument parser")


def test_the_lock_file_pins_versions_a_fresh_machine_can_fetch():
    """requirements.lock holds name==version lines only: a ``name @ file://…`` line (what
    ``pip freeze`` writes for a package installed from a local wheel) fails `make setup`
    on every other machine."""
    lock = (Path(__file__).resolve().parent.parent / "requirements.lock").read_text()
    pins = [ln for ln in lock.splitlines() if ln.strip() and not ln.startswith("#")]
    assert pins, "requirements.lock is empty"
    bad = [ln for ln in pins if not re.fullmatch(r"[A-Za-z0-9_.\-]+==[A-Za-z0-9_.+!\-]+", ln.strip())]
    assert not bad, f"requirements.lock: not name==version: {bad}"

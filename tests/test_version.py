"""The run key's ``code_version`` moves when what runs changes, and only then: comments,
docstrings and formatting of a hashed module keep every key (suite/version.py)."""

import ast
import shutil

import pytest

from suite import version
from suite.version import RUN_SOURCES, ROOT, _files, code_version, runnable_text

CONTROLLERS = ("integrator", "lqg", "eof", "pets", "po4ao", "theoretical")


@pytest.fixture
def tree(tmp_path):
    """A copy of the files the keys hash (the same relative paths under ``tmp_path``)."""
    for p in _files(ROOT, RUN_SOURCES):
        dest = tmp_path / p.relative_to(ROOT)
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(p, dest)
    yield tmp_path
    version.code_version.cache_clear()


def _keys(root):
    version.code_version.cache_clear()  # the files under root change between calls
    return {c: code_version(c, root) for c in CONTROLLERS} | {"all": code_version(None, root)}


class _Redocument(ast.NodeTransformer):
    """Every module, class and function gets another docstring (a new one where it had none)."""

    def _doc(self, node):
        self.generic_visit(node)
        doc = ast.Expr(ast.Constant("another docstring, with\n  other lines"))
        has = node.body and isinstance(node.body[0], ast.Expr) and isinstance(getattr(node.body[0], "value", None),
                                                                               ast.Constant)
        node.body = [doc, *(node.body[1:] if has and isinstance(node.body[0].value.value, str) else node.body)]
        return node

    visit_Module = visit_ClassDef = visit_FunctionDef = visit_AsyncFunctionDef = _doc


def test_comments_docstrings_and_formatting_keep_every_key(tree):
    before = _keys(tree)
    for p in _files(tree, RUN_SOURCES):
        text = p.read_text()
        if p.suffix == ".py":
            # ast.unparse rewrites every line (quotes, parentheses, line breaks) and drops the comments
            new = ast.unparse(ast.fix_missing_locations(_Redocument().visit(ast.parse(text))))
            p.write_text("# a comment\n\n" + new.replace("\n", "\n\n", 3) + "\n# the end\n")
        else:
            p.write_text("// a comment\n/* a block\n   comment */\n" + text.replace("\n", "\n\n") + "\n")
    assert _keys(tree) == before


def test_a_change_to_code_moves_the_keys_it_should(tree):
    before = _keys(tree)
    lqg = tree / "controllers/lqg.py"
    lqg.write_text(lqg.read_text() + "\n_UNUSED = 1\n")
    after = _keys(tree)
    assert after["lqg"] != before["lqg"] and after["all"] != before["all"]
    assert after["integrator"] == before["integrator"] and after["po4ao"] == before["po4ao"]
    plant = tree / "suite/plant.py"
    plant.write_text(plant.read_text() + "\n_UNUSED = 2\n")
    moved = _keys(tree)
    assert all(moved[c] != after[c] for c in moved)


def test_the_kernel_source_keys_its_code_but_not_its_comments(tmp_path):
    cpp = tmp_path / "k.cpp"
    cpp.write_text('int f() { return 1; } // one\nconst char *s = "// kept";\n')
    base = runnable_text(cpp)
    cpp.write_text('/* c */ int f()  {\n  return 1;  }\nconst char *s = "// kept"; // two\n')
    assert runnable_text(cpp) == base
    cpp.write_text('int f() { return 2; }\nconst char *s = "// kept";\n')
    assert runnable_text(cpp) != base
    cpp.write_text('int f() { return 1; }\nconst char *s = "// other";\n')
    assert runnable_text(cpp) != base  # a string literal is code, even when it looks like a comment


def test_a_string_statement_is_left_out_but_a_string_value_is_kept(tmp_path):
    py = tmp_path / "m.py"
    py.write_text('x = 1\n"""about x"""\ndef f():\n    "doc"\n    return "value"\n')
    base = runnable_text(py)
    py.write_text("x = 1\ndef f():\n    return 'value'\n")
    assert runnable_text(py) == base
    py.write_text("x = 1\ndef f():\n    return 'other'\n")
    assert runnable_text(py) != base

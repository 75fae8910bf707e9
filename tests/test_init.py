"""The ``xaer`` package itself: its lazy exports are typed for a type checker (the real
signature of ``xaer.load_agent``, an error for a name it does not export), while ``import
xaer`` still imports none of them (tests/test_layers.py)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import xaer

ROOT = Path(__file__).resolve().parents[1]
INIT = ROOT / "src" / "xaer" / "__init__.py"


def _type_checking_imports() -> dict[str, str]:
    """name -> module of every ``from M import name`` under ``if TYPE_CHECKING:`` in
    xaer/__init__.py."""
    found: dict[str, str] = {}
    for node in ast.parse(INIT.read_text()).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and (
                node.test.id == "TYPE_CHECKING"):
            for child in node.body:
                if isinstance(child, ast.ImportFrom) and child.module:
                    found.update({alias.name: child.module for alias in child.names})
    return found


def test_every_lazy_export_is_imported_for_the_type_checker_and_listed():
    assert _type_checking_imports() == xaer.LAZY_EXPORTS
    assert set(xaer.LAZY_EXPORTS) <= set(xaer.__all__)
    for name in xaer.__all__:
        assert getattr(xaer, name) is not None


def test_an_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'load_agnet'"):
        xaer.load_agnet  # noqa: B018


def test_mypy_sees_the_lazy_exports_signatures_and_rejects_other_names(tmp_path):
    api = pytest.importorskip("mypy.api")
    snippet = tmp_path / "snippet.py"
    snippet.write_text("import xaer\n\n"
                       "reveal_type(xaer.load_agent)\n"
                       "xaer.load_agnet('runs/x')\n")
    modules = sorted({ROOT / "src" / (m.replace(".", "/") + ".py")
                      for m in xaer.LAZY_EXPORTS.values()})
    # The project's settings; only the files named here are analysed (their other imports
    # are skipped, as Any), so that a cold cache takes seconds, not the minutes of torch.
    stdout, stderr, _ = api.run([
        str(snippet), str(INIT), *map(str, modules),
        "--config-file", str(ROOT / "pyproject.toml"), "--follow-imports", "skip",
        "--cache-dir", str(tmp_path / "mypy-cache"), "--no-error-summary",
        "--hide-error-context", "--no-pretty"])
    lines = [line for line in stdout.splitlines() if line.startswith(str(snippet))]
    assert not stderr, stderr
    assert len(lines) == 2, stdout
    assert lines[0].endswith('Revealed type is "def (run_dir: str | pathlib.Path) -> '
                             'xaer.training.evaluate.TrainedAgent"'), lines[0]
    assert 'Module has no attribute "load_agnet"' in lines[1], lines[1]
    assert lines[1].endswith("[attr-defined]"), lines[1]

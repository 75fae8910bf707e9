"""Every Python example in the guides runs as a reader would run it: each block on its own, in
a fresh namespace and a fresh empty working directory, with nothing from the test harness
(a block that needs what an earlier block made makes it itself)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GUIDES = [
    "README.md",
    "docs/cultures.md",
    "docs/envs.md",
    "docs/graphdrive.md",
    "docs/replay.md",
    "docs/agents.md",
    "docs/training.md",
    "docs/experiments.md",
    "docs/explainers.md",
    "docs/own_culture.md",
    "docs/sb3.md",
]
BLOCK = re.compile(r"```python\n(.*?)```", re.DOTALL)
# Examples of an optional extra (the xaer module they import: the library it needs), skipped
# where that is not installed
NEEDS = {"xaer.integrations.sb3": "stable_baselines3", "xaer.explainers.highway": "highway_env"}
# What a user-facing example never imports
TEST_TOOLS = re.compile(r"^\s*(import|from)\s+(pytest|hypothesis|unittest|tests)\b", re.MULTILINE)


def _blocks(guide: str) -> list[str]:
    return BLOCK.findall((ROOT / guide).read_text())


EXAMPLES = [(guide, i) for guide in GUIDES for i in range(len(_blocks(guide)))]


def test_every_guide_with_python_examples_is_listed():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    with_examples = {str(p.relative_to(ROOT)) for p in pages if BLOCK.search(p.read_text())}
    assert with_examples == set(GUIDES)


@pytest.mark.parametrize(("guide", "index"), EXAMPLES,
                         ids=[f"{guide}-{i + 1}" for guide, i in EXAMPLES])
def test_example_runs_alone(guide, index, tmp_path, monkeypatch):
    block = _blocks(guide)[index]
    for module, library in NEEDS.items():
        if module in block:
            pytest.importorskip(library)
    name = f"{guide} example {index + 1}"
    assert not TEST_TOOLS.search(block), f"{name} imports a test tool"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__main__"}
    try:
        exec(compile(block, name, "exec"), namespace)
    except Exception as exc:
        pytest.fail(f"{name} failed on its own: {exc!r}\n{block}")

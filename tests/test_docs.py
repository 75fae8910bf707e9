"""Every Python example in the guides runs (each file's blocks in order, one namespace)."""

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
# Guides about an optional extra: skipped where it is not installed (make test-oldest)
NEEDS = {"docs/sb3.md": "stable_baselines3"}


@pytest.mark.parametrize("guide", GUIDES)
def test_guide_examples_run(guide, tmp_path, monkeypatch):
    if guide in NEEDS:
        pytest.importorskip(NEEDS[guide])
    blocks = BLOCK.findall((ROOT / guide).read_text())
    assert blocks, f"{guide} has no python examples"
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for i, block in enumerate(blocks):
        try:
            exec(compile(block, f"{guide} example {i + 1}", "exec"), namespace)
        except Exception as exc:
            pytest.fail(f"{guide} example {i + 1} failed: {exc!r}\n{block}")

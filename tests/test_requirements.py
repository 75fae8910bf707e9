"""pyproject.toml's ranges, requirements/oldest.txt (their lower bounds, for make test-oldest)
and requirements/lock.txt (the pinned versions of make test, make run and CI) agree."""

import re
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
REQUIREMENT = re.compile(r"^([A-Za-z0-9_.\-]+)(\[[^\]]*\])?((?:\s*[<>=!~]=?\s*[^,;\s]+,?)*)$")
LINTERS = {"ruff", "mypy"}  # run on the lock's versions only (make test)
# and the documentation site's tools, on the lock's versions only too (make docs)
DOCS_TOOLS = {"mkdocs", "mkdocs-material", "mkdocstrings"}


def _name(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _version(text: str) -> tuple[int, ...]:
    """The release numbers, without trailing zeros (1.26 == 1.26.0) or a local label."""
    parts = [int(part) for part in re.findall(r"\d+", text.split("+")[0])]
    while parts and parts[-1] == 0:
        parts.pop()
    return tuple(parts)


def _specs(requirement: str) -> tuple[str, list[tuple[str, str]]]:
    match = REQUIREMENT.match(requirement.replace(" ", ""))
    assert match, f"cannot read the requirement {requirement!r}"
    specs = re.findall(r"([<>=!~]=?)([^,]+)", match.group(3))
    return _name(match.group(1)), specs


def _pins(path: str) -> dict[str, str]:
    pins = {}
    for line in (ROOT / path).read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"{path}: {line!r} is not name==version"
            pins[_name(name.split("[")[0])] = version
    return pins


def _declared() -> list[str]:
    extras = PROJECT["optional-dependencies"]
    return PROJECT["dependencies"] + [r for rs in extras.values() for r in rs]


@pytest.mark.parametrize("requirement", _declared())
def test_each_requirement_is_a_range_with_a_lower_bound(requirement):
    _, specs = _specs(requirement)
    ops = [op for op, _ in specs]
    assert ">=" in ops, f"{requirement} has no lower bound"
    assert set(ops) <= {">=", "<"}, f"{requirement}: ranges only (>= and a known-broken <)"


def test_oldest_pins_exactly_the_lower_bounds():
    oldest = _pins("requirements/oldest.txt")
    for requirement in PROJECT["dependencies"] + PROJECT["optional-dependencies"]["dev"]:
        name, specs = _specs(requirement)
        if name in LINTERS | DOCS_TOOLS:
            continue
        low = dict(specs)[">="]
        assert name in oldest, f"requirements/oldest.txt lacks {name}=={low}"
        assert _version(oldest[name]) == _version(low), (
            f"requirements/oldest.txt has {name}=={oldest[name]}, the lower bound is {low}")


def test_lock_pins_every_requirement_within_its_range():
    lock = _pins("requirements/lock.txt")
    assert "xaer" not in lock
    assert "+" not in lock["torch"], "pin torch without a local label (2.13.0 matches +cpu)"
    for requirement in _declared():
        name, specs = _specs(requirement)
        assert name in lock, f"requirements/lock.txt lacks {name}"
        version = _version(lock[name])
        for op, bound in specs:
            ok = version >= _version(bound) if op == ">=" else version < _version(bound)
            assert ok, f"requirements/lock.txt has {name}=={lock[name]}, outside {requirement}"

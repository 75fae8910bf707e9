"""The documentation site's configuration (mkdocs.yml; `make docs` builds it with --strict):
every page of docs/ is in its nav, and every public module has an API reference page."""

from pathlib import Path

import yaml

from xaer.commands.train import build_parser

ROOT = Path(__file__).resolve().parents[1]
CONFIG = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
PUBLIC = ["cultures", "envs", "replay", "agents", "training", "analysis", "grid",
          "integrations.sb3", "wrappers", "explainers"]


def _pages(nav) -> list[str]:
    pages: list[str] = []
    for entry in nav:
        for value in entry.values():
            pages += _pages(value) if isinstance(value, list) else [value]
    return pages


def test_every_guide_is_in_the_nav_and_every_nav_page_exists():
    pages = _pages(CONFIG["nav"])
    docs = ROOT / CONFIG["docs_dir"]
    assert sorted(pages) == sorted(str(p.relative_to(docs)) for p in docs.rglob("*.md"))


def test_every_public_module_has_an_api_page():
    pages = _pages(CONFIG["nav"])
    documented = set()
    for page in (p for p in pages if p.startswith("api/")):
        text = (ROOT / CONFIG["docs_dir"] / page).read_text()
        documented |= {line[4:].strip() for line in text.splitlines() if line.startswith(":::")}
    assert {f"xaer.{module}" for module in PUBLIC} <= documented


def test_the_train_help_names_the_site_page():
    assert "training.html" in build_parser().description
    assert CONFIG["use_directory_urls"] is False  # so that training.md becomes training.html

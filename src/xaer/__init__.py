"""xaer: explanation-aware experience replay (XAER) in rule-dense environments."""

from typing import Any

__version__ = "0.1.0"

from xaer import envs as _envs  # noqa: E402,F401  (registers the xaer/ Gymnasium ids)

# Names handed out on first use (PEP 562), so that ``import xaer`` stays light and imports
# nothing above the environments: name -> the module that defines it.
LAZY_EXPORTS = {"load_agent": "xaer.training.evaluate"}


def __getattr__(name: str) -> Any:
    if name in LAZY_EXPORTS:
        import importlib

        return getattr(importlib.import_module(LAZY_EXPORTS[name]), name)
    raise AttributeError(f"module 'xaer' has no attribute {name!r}")

"""xaer: explanation-aware experience replay (XAER) in rule-dense environments."""

from typing import TYPE_CHECKING

__version__ = "0.1.0"

from xaer import envs as _envs  # noqa: E402,F401  (registers the xaer/ Gymnasium ids)

# Names handed out on first use (PEP 562), so that ``import xaer`` stays light and imports
# nothing above the environments: name -> the module that defines it.
LAZY_EXPORTS = {"load_agent": "xaer.training.evaluate"}

__all__ = ["LAZY_EXPORTS", "__version__", "load_agent"]

if TYPE_CHECKING:
    # The type checker sees each lazy export as the name it stands for (its real signature),
    # and, with no module ``__getattr__`` to fall back on, rejects any other attribute.
    # tests/test_init.py checks that these imports and LAZY_EXPORTS agree.
    from xaer.training.evaluate import load_agent
else:

    def __getattr__(name: str) -> object:
        if name in LAZY_EXPORTS:
            import importlib

            return getattr(importlib.import_module(LAZY_EXPORTS[name]), name)
        raise AttributeError(f"module 'xaer' has no attribute {name!r}")

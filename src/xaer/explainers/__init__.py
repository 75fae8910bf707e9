"""Ready explainers for other libraries' environments, by name (``--explainer NAME``).

An explainer is an explain function with the fixed tuple of labels it emits; its module is
imported only when asked for, since it imports the library it explains. The extra that
installs that library is named after the explainer (``pip install 'xaer[highway]'``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from xaer.wrappers import ExplainFn

# name -> "module:attribute" of its Explainer.
EXPLAINERS: dict[str, str] = {"highway": "xaer.explainers.highway:EXPLAINER"}


@dataclass(frozen=True)
class Explainer:
    """An explain function and every label it can emit (in mask bit order)."""

    explain: ExplainFn
    labels: tuple[str, ...]

    def wrap(self, env: Any) -> Any:
        """``env`` (single or vector) wrapped with :class:`xaer.wrappers.Explain`."""
        from xaer.wrappers import Explain

        return Explain(env, self.explain, self.labels)


def load_explainer(name: str) -> Explainer:
    """The explainer registered as ``name`` (importing the library it explains).

    An unknown name is a ``ValueError`` listing the known ones; a library that is not
    installed an ``ImportError`` saying which extra installs it.
    """
    if name not in EXPLAINERS:
        raise ValueError(f"unknown explainer {name!r}; choose one of {sorted(EXPLAINERS)}")
    module, _, attribute = EXPLAINERS[name].partition(":")
    try:
        loaded = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name is None or exc.name.startswith("xaer"):
            raise
        raise ImportError(f"explainer {name!r} needs {exc.name!r}, which is not installed: "
                          f"pip install 'xaer[{name}]'") from None
    return getattr(loaded, attribute)

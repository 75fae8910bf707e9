"""xaer: explanation-aware experience replay (XAER) in rule-dense environments."""

__version__ = "0.1.0"

from xaer import envs as _envs  # noqa: E402,F401  (registers the xaer/ Gymnasium ids)

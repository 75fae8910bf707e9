"""An explainer for highway-env's highway tasks (``highway-v0``, ``highway-fast-v0``).

highway-env already decomposes its reward: ``info["rewards"]`` holds the value of each
term (``collision_reward``, ``right_lane_reward``, ``high_speed_reward``, ``on_road_reward``,
each in [0, 1]) before the config's weights are applied. The explanation of a step is the
terms that were active (value > 0), plus ``off_road`` when the ego vehicle left the road
(``on_road_reward`` is 0, i.e. ``not vehicle.on_road``, which zeroes the whole reward).
Every step has at least one label, since a vehicle is either on or off the road.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

try:
    import highway_env  # noqa: F401  (registers highway-v0, highway-fast-v0, ...)
except ModuleNotFoundError as exc:
    raise ImportError(
        f"xaer.explainers.highway needs highway-env, which is not installed ({exc}): "
        'pip install "xaer[highway]" (from a checkout of xaer: pip install -e ".[highway]")'
    ) from exc

from xaer.explainers import Explainer
from xaer.wrappers import ExplanationError

REWARD_TERMS = ("collision_reward", "right_lane_reward", "high_speed_reward", "on_road_reward")
HIGHWAY_LABELS = (*REWARD_TERMS, "off_road")
"""Every label, in mask bit order: the four reward terms of highway-env, then ``off_road``."""


def explain(obs: Any, action: Any, reward: Any, next_obs: Any, terminated: bool,
            truncated: bool, info: Mapping[str, Any]) -> tuple[str, ...]:
    """The active reward terms of a highway step (and ``off_road``), in HIGHWAY_LABELS order.

    ``collision_reward`` is active exactly when ``info["crashed"]``; ``right_lane_reward``
    when the vehicle is on (or changing into) a lane right of the leftmost;
    ``high_speed_reward`` when its forward speed is above ``reward_speed_range[0]`` (20 m/s);
    ``on_road_reward`` while it is on the road, ``off_road`` otherwise.
    """
    terms = info.get("rewards")
    if not isinstance(terms, Mapping) or set(terms) != set(REWARD_TERMS):
        found = sorted(terms) if isinstance(terms, Mapping) else terms
        raise ExplanationError(
            f"the highway explainer reads highway-env's info['rewards'] with the terms "
            f"{list(REWARD_TERMS)}; this env's info has {found!r} (info keys: {sorted(info)})")
    labels = [name for name in REWARD_TERMS if terms[name] > 0]
    if not terms["on_road_reward"] > 0:
        labels.append("off_road")
    return tuple(labels)


EXPLAINER = Explainer(explain, HIGHWAY_LABELS)


def make_env(env_id: str = "highway-fast-v0", **kwargs: Any) -> gym.Env:
    """``gym.make(env_id, **kwargs)`` wrapped with the highway explainer (its default
    Kinematics observation: a (5, 5) float32 Box, which xaer's agents take as it is)."""
    return EXPLAINER.wrap(gym.make(env_id, **kwargs))

"""The reference policies under their former path; they live in ``xaer.envs.policies``."""

from xaer.envs.policies import POLICIES, random_policy, rule_aware_policy

__all__ = ["POLICIES", "random_policy", "rule_aware_policy"]

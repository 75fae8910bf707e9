"""The reference policies and the ``xaer explain`` main job."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import xaer  # noqa: F401
from xaer.analysis.rollouts import roll_out, run_explain
from xaer.envs.policies import random_policy, rule_aware_policy


@pytest.mark.parametrize(("level", "ceiling"), [("Easy", 23.4), ("Medium", 17.3), ("Hard", 14.0)])
def test_rule_aware_policy_reaches_the_greedy_ceiling(level, ceiling):
    # docs/design.md: the greedy rule-aware policy's median return over 400 episodes.
    env = gym.make(f"xaer/GridDrive-{level}-v0")
    result = roll_out(env, rule_aware_policy, episodes=100, seed=1)
    assert abs(np.median(result.returns) - ceiling) < 1.5
    assert "moving_forward" in result.labels


def test_random_policy_gets_tickets_in_hard():
    env = gym.make("xaer/GridDrive-Hard-v0")
    result = roll_out(env, random_policy, episodes=300, seed=2)
    tickets = sum(length < 32 for length in result.lengths)  # only a ticket ends it early
    # docs/design.md: about two thirds of random steps in Hard get a ticket; episodes ~1.5 steps
    assert 0.55 < tickets / sum(result.lengths) < 0.75
    assert 1.2 < np.mean(result.lengths) < 1.9
    assert result.ticket is not None and result.ticket.startswith("PRO claims:")
    assert result.ticket.endswith("a ticket")


def test_rule_aware_policy_refuses_other_envs():
    with pytest.raises(TypeError, match="drives GridDrive"):
        rule_aware_policy(gym.make("CartPole-v1"), None, np.random.default_rng(0))


def test_explain_prints_table_and_writes_frames(tmp_path: Path, capsys):
    assert run_explain(episodes=3, seed=0, out=tmp_path) == 0
    out = capsys.readouterr().out
    assert out.count("| xaer/GridDrive-") == 6
    for level in ("Easy", "Medium", "Hard"):
        frame = tmp_path / f"GridDrive-{level}-v0.png"
        assert frame.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="at least 1"):
        run_explain(episodes=0, out=tmp_path)


def test_a_bad_culture_is_an_error_before_any_output(tmp_path: Path, capsys):
    from xaer.commands.explain import main

    assert main(["--culture", str(tmp_path / "missing.yaml"), "--episodes", "2",
                 "--out", str(tmp_path / "frames")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "unknown culture" in captured.err
    assert not (tmp_path / "frames").exists()

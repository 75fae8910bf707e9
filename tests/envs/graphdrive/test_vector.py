"""GraphDrive vectorised: step-for-step equality with single envs, auto-reset modes,
explanation masks, bad input."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import xaer  # noqa: F401  (registers the ids)
from xaer.envs.graphdrive.env import GraphDriveEnv
from xaer.envs.graphdrive.vector import GraphDriveVectorEnv
from xaer.envs.labels import decode_masks


def _make(level="Hard", sparse=False, n=6, mode=AutoresetMode.NEXT_STEP):
    suffix = "-Sparse" if sparse else ""
    return gym.make_vec(f"xaer/GraphDrive-{level}{suffix}-v0", num_envs=n,
                        vectorization_mode="vector_entry_point", autoreset_mode=mode)


def _actions(rng, n):
    """Random actions with a forward bias so that episodes also reach new roads."""
    a = rng.uniform(-1, 1, size=(n, 2))
    a[:, 0] *= rng.choice([1.0, 0.05], size=n)
    return a.astype(np.float32)


@pytest.mark.parametrize(
    ("level", "sparse", "mode"),
    [
        ("Hard", False, AutoresetMode.NEXT_STEP),
        ("Hard", True, AutoresetMode.SAME_STEP),
        ("Easy", False, AutoresetMode.SAME_STEP),
        ("Medium", True, AutoresetMode.NEXT_STEP),
    ],
)
def test_vector_equals_single_envs_step_for_step(level, sparse, mode):
    n, seed = 6, 40
    venv = _make(level, sparse, n, mode)
    assert venv.metadata["autoreset_mode"] == mode
    labels = venv.unwrapped.explanation_labels
    singles = [GraphDriveEnv(level.lower(), sparse=sparse) for _ in range(n)]
    assert labels == singles[0].explanation_labels
    vobs, _ = venv.reset(seed=seed)
    sobs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(singles)])
    np.testing.assert_array_equal(vobs, sobs)
    rng = np.random.default_rng(0)
    pending = [False] * n
    episodes = 0
    seen = set()
    for _ in range(800):
        actions = _actions(rng, n)
        vobs, vrew, vterm, vtrunc, infos = venv.step(actions)
        expl = decode_masks(infos["explanation"], labels)
        for i, env in enumerate(singles):
            if pending[i]:  # NEXT_STEP: this step resets env i and ignores its action
                obs, _ = env.reset()
                pending[i] = False
                assert (vrew[i], vterm[i], vtrunc[i]) == (0.0, False, False)
                assert not infos["_explanation"][i] and infos["explanation"][i] == 0
                np.testing.assert_array_equal(vobs[i], obs)
                continue
            obs, r, te, tr, info = env.step(actions[i])
            assert (vrew[i], vterm[i], vtrunc[i]) == (r, te, tr)
            assert expl[i] == info["explanation"] and infos["_explanation"][i]
            seen.update(info["explanation"])
            if te or tr:
                episodes += 1
                if mode == AutoresetMode.SAME_STEP:
                    assert infos["_final_obs"][i]
                    np.testing.assert_array_equal(infos["final_obs"][i], obs)
                    obs, _ = env.reset()
                else:
                    pending[i] = True
            elif mode == AutoresetMode.SAME_STEP:
                assert not infos["_final_obs"][i]
            np.testing.assert_array_equal(vobs[i], obs)
    assert episodes > 100
    assert np.array_equal(venv.unwrapped.episodes, [e.episode for e in singles])
    assert len(seen) >= 4  # junctions, roads and several terminal reasons were exercised


def test_spaces_and_make_vec():
    venv = _make("Medium", n=3)
    env = venv.unwrapped
    assert isinstance(env, GraphDriveVectorEnv)
    assert venv.single_action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    assert venv.single_observation_space.shape == (96,)
    assert venv.action_space.shape == (3, 2)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (3, 96) and obs.dtype == np.float32
    assert venv.observation_space.contains(obs)
    _, _, _, _, infos = venv.step(np.zeros((3, 2), np.float32))
    assert infos["explanation"].dtype == np.uint64 and infos["explanation"].shape == (3,)


def test_seed_list_and_unseeded_resets():
    venv = _make("Easy", n=2)
    a, _ = venv.reset(seed=[7, 9])
    single = GraphDriveEnv("easy")
    np.testing.assert_array_equal(a[1], single.reset(seed=9)[0])
    venv.reset()
    assert venv.unwrapped.episodes.tolist() == [1, 1]
    np.testing.assert_array_equal(venv.reset(seed=[7, 9])[0], a)
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="non-negative"):
        venv.reset(seed=-1)
    other = _make("Easy", n=2)
    other.unwrapped.np_random = np.random.default_rng(3)
    again = _make("Easy", n=2)
    again.unwrapped.np_random = np.random.default_rng(3)
    np.testing.assert_array_equal(other.reset()[0], again.reset()[0])


@pytest.mark.parametrize(
    "actions",
    [np.zeros((4, 2)), np.zeros((3, 3)), np.full((3, 2), np.nan), np.full((3, 2), 1.5)],
)
def test_bad_actions_are_rejected_and_change_nothing(actions):
    venv = _make("Hard", n=3)
    venv.reset(seed=0)
    venv.step(np.full((3, 2), 0.2, np.float32))
    poses = venv.unwrapped.poses
    with pytest.raises(ValueError, match="actions"):
        venv.step(actions)
    np.testing.assert_array_equal(venv.unwrapped.poses, poses)


def test_step_before_reset_and_bad_constructor_arguments():
    with pytest.raises(RuntimeError, match="reset"):
        GraphDriveVectorEnv(2, "easy").step(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="num_envs"):
        GraphDriveVectorEnv(0)
    with pytest.raises(TypeError, match="num_envs"):
        GraphDriveVectorEnv(2.5)
    with pytest.raises(ValueError, match="autoreset_mode"):
        GraphDriveVectorEnv(2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="NEXT_STEP and SAME_STEP"):
        GraphDriveVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED)
    with pytest.raises(ValueError, match="render_mode"):
        GraphDriveVectorEnv(2, render_mode="human")


def test_render_gives_one_frame_per_env():
    venv = GraphDriveVectorEnv(2, "easy", render_mode="rgb_array")
    venv.reset(seed=0)
    frames = venv.render()
    assert len(frames) == 2 and frames[0].shape == (512, 512, 3)


def test_reset_mask_resets_only_the_chosen_envs():
    venv = _make("Easy", n=3)
    first, _ = venv.reset(seed=5)
    venv.step(np.full((3, 2), 0.3, np.float32))
    moved = venv.unwrapped.poses
    obs, _ = venv.reset(options={"reset_mask": np.array([False, True, False])})
    assert venv.unwrapped.episodes.tolist() == [0, 1, 0]
    np.testing.assert_array_equal(venv.unwrapped.poses[[0, 2]], moved[[0, 2]])
    single = GraphDriveEnv("easy")
    single.reset(seed=6)
    np.testing.assert_array_equal(obs[1], single.reset()[0])
    obs, _ = venv.reset(seed=5, options={"reset_mask": np.array([False, True, False])})
    np.testing.assert_array_equal(obs[1], first[1])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0, 1])})
    with pytest.raises(ValueError, match="unknown reset options"):
        venv.reset(options={"network": None})


#: Mean random-policy episode lengths of the paper's code (docs/design.md).
REFERENCE_LENGTHS = {"Easy": 18.5, "Medium": 18.3, "Hard": 14.6}


@pytest.mark.parametrize("level", ["Easy", "Medium", "Hard"])
def test_random_policy_statistics_match_the_reference(level):
    n, per_env = 256, 10
    venv = _make(level, n=n, mode=AutoresetMode.SAME_STEP)
    labels = venv.unwrapped.explanation_labels
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    junction = np.uint64(1 << labels.index("is_in_junction"))
    off_road = np.uint64(1 << labels.index("not_staying_on_the_road"))
    count, length, in_junction = np.zeros(n, int), np.zeros(n, int), np.zeros(n, int)
    lengths, junction_steps, off = [], 0, 0
    while (count < per_env).any():
        _, _, term, trunc, infos = venv.step(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
        length += 1
        in_junction += (infos["explanation"] & junction) != 0
        ended = term | trunc
        keep = ended & (count < per_env)
        lengths += length[keep].tolist()
        junction_steps += int(in_junction[keep].sum())
        off += int((keep & ((infos["explanation"] & off_road) != 0)).sum())
        length[ended], in_junction[ended] = 0, 0
        count += ended
    mean = np.mean(lengths)
    assert abs(mean - REFERENCE_LENGTHS[level]) < 4 * np.std(lengths) / np.sqrt(len(lengths)) + 1
    share = junction_steps / np.sum(lengths)
    assert 0.6 < share < 0.75 if level != "Hard" else 0.8 < share < 0.9
    assert off / len(lengths) > 0.4  # leaving the road is the most frequent end

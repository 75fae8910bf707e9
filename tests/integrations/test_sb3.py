"""xaer.integrations.sb3: xaer's buffer inside Stable-Baselines3's DQN, SAC and TD3, the
weighted XA variants, and their equality with SB3 when given SB3's own buffer. Slow
(``-m slow``): the learning evidence of docs/sb3.md."""

import copy
import json
import pickle
import time
from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

pytest.importorskip("stable_baselines3")  # the sb3 extra

from stable_baselines3 import DQN, SAC, TD3  # noqa: E402
from stable_baselines3.common.buffers import ReplayBuffer  # noqa: E402
from stable_baselines3.common.env_util import make_vec_env  # noqa: E402
from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402

import xaer  # noqa: E402, F401  (registers the xaer/ environments)
from xaer.integrations.sb3 import (  # noqa: E402
    XADQN,
    XASAC,
    XATD3,
    XAReplayBuffer,
    XAReplayBufferSamples,
)

GRID = "xaer/GridDrive-Medium-v0"
SMALL = {"net_arch": [32, 32]}


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny networks run fastest on one thread on a shared machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _dqn(cls=XADQN, env="CartPole-v1", buffer_kwargs=None, **kwargs):
    options = {"learning_starts": 100, "buffer_size": 1_000, "batch_size": 32,
               "train_freq": 4, "target_update_interval": 50, "seed": 0, "device": "cpu",
               "policy_kwargs": dict(SMALL)}
    if buffer_kwargs is not None:
        options |= {"replay_buffer_class": XAReplayBuffer, "replay_buffer_kwargs": buffer_kwargs}
    return cls("MlpPolicy", env, **(options | kwargs))


def _continuous(cls, buffer_kwargs=None, **kwargs):
    options = {"learning_starts": 100, "buffer_size": 1_000, "batch_size": 32, "seed": 0,
               "device": "cpu", "policy_kwargs": dict(SMALL)}
    if buffer_kwargs is not None:
        options |= {"replay_buffer_class": XAReplayBuffer, "replay_buffer_kwargs": buffer_kwargs}
    return cls("MlpPolicy", "Pendulum-v1", **(options | kwargs))


def _buffer(obs_space=None, act_space=None, size=100, **kwargs):
    obs_space = obs_space or spaces.Box(-1.0, 1.0, (3,), np.float32)
    act_space = act_space or spaces.Discrete(4)
    return XAReplayBuffer(size, obs_space, act_space, device="cpu",
                          **({"scheme": "none", "seed": 0} | kwargs))


def _step(rng, n_envs=1, obs_dim=3):
    obs = rng.random((n_envs, obs_dim), dtype=np.float32)
    return (obs, obs + 1, rng.integers(0, 4, n_envs), rng.random(n_envs).astype(np.float32),
            np.zeros(n_envs, bool))


def _stored_sizes(buf):
    return {k: v["size"] for k, v in buf.cluster_stats()["clusters"].items() if v["size"]}


# ---------------------------------------------------------------------- inside SB3
@pytest.mark.parametrize("algo", ["dqn", "sac", "td3"])
def test_trains_inside_sb3_algorithms(algo):
    """SB3's own classes accept the buffer; clusters fill and are sampled (CartPole's
    constant reward would leave "better" empty: DQN runs on GridDrive)."""
    if algo == "dqn":
        model = _dqn(DQN, env=GRID, buffer_kwargs={"scheme": "how", "seed": 0})
    else:
        model = _continuous({"sac": SAC, "td3": TD3}[algo],
                            buffer_kwargs={"scheme": "how", "seed": 0})
    model.learn(300)
    buf = model.replay_buffer
    assert isinstance(buf, XAReplayBuffer) and len(buf) == 300 == buf.size() == buf.pos
    clusters = buf.cluster_stats()["clusters"]
    assert set(clusters) == {"better", "worse"}
    assert sum(c["size"] for c in clusters.values()) == 300
    assert all(c["size"] > 0 and c["times_sampled"] > 0 for c in clusters.values())
    assert sum(c["times_sampled"] for c in clusters.values()) == 32 * model._n_updates
    assert np.isfinite([p.detach().sum().item() for p in model.policy.parameters()]).all()


def test_griddrive_clusters_carry_the_environments_labels():
    """On GridDrive with how+why the clusters are the env's labels, each better/worse."""
    env = gym.make(GRID)
    model = _dqn(XADQN, env=env, buffer_kwargs={"scheme": "how+why", "xi": 3.0, "seed": 0})
    model.learn(400)
    sizes = _stored_sizes(model.replay_buffer)
    labels = set(env.unwrapped.explanation_labels)
    assert sum(sizes.values()) == 400
    seen = {name.rsplit("|", 1)[0] for name in sizes}
    assert seen <= labels and len(seen) >= 3, sizes
    assert {name.rsplit("|", 1)[1] for name in sizes} == {"better", "worse"}
    assert "moving_forward|better" in sizes


def test_xadqn_weights_its_loss_and_updates_priorities():
    """One XADQN gradient step: loss = mean(weights · Huber) and the sampled transitions'
    priorities become (|Q − target| + eps) ** alpha, computed from the pre-step networks."""
    model = _dqn(buffer_kwargs={"scheme": "how", "seed": 0, "alpha": 0.6, "eps": 1e-6},
                 learning_starts=10_000)
    model.learn(300, log_interval=None)
    buf = model.replay_buffer
    assert buf.cluster_stats()["P_min"] == pytest.approx(1 / 300)  # all priorities 1
    drawn = []
    sample = buf.sample
    buf.sample = lambda *a, **k: drawn.append(sample(*a, **k)) or drawn[-1]
    q_net, q_target = copy.deepcopy(model.q_net), copy.deepcopy(model.q_net_target)
    model.train(gradient_steps=1, batch_size=64)
    (data,) = drawn
    assert isinstance(data, XAReplayBufferSamples) and data.weights.shape == (64, 1)
    with torch.no_grad():
        target = data.rewards + (1 - data.dones) * 0.99 * q_target(
            data.next_observations).max(dim=1).values.reshape(-1, 1)
        current = q_net(data.observations).gather(1, data.actions.long())
        huber = torch.nn.functional.smooth_l1_loss(current, target, reduction="none")
    td = (current - target).abs().numpy()[:, 0]
    assert model.logger.name_to_value["train/loss"] == pytest.approx(
        (huber * data.weights).mean().item(), rel=1e-6)
    got = buf.xa_buffer.priorities(data.indices)
    assert np.allclose(got, (td + 1e-6) ** 0.6, rtol=1e-5)
    assert not np.allclose(got, 1.0)


@pytest.mark.parametrize("cls", [XASAC, XATD3])
def test_xa_continuous_update_priorities(cls):
    """XASAC/XATD3 set the priorities of what they sampled (all 1 before training)."""
    model = _continuous(cls, buffer_kwargs={"scheme": "how", "seed": 0},
                        learning_starts=10_000)
    model.learn(200)
    buf = model.replay_buffer
    updates = []
    update = buf.update_priorities
    buf.update_priorities = lambda i, td: updates.append((i, td)) or update(i, td)
    before = buf.cluster_stats()
    assert sum(c["priority_mass"] for c in before["clusters"].values()) == pytest.approx(200)
    model.train(gradient_steps=3, batch_size=32)
    assert len(updates) == 3
    for indices, td in updates:
        assert indices.shape == td.shape == (32,) and (td >= 0).all()
    indices, td = updates[-1]
    # a transition drawn twice gets the later update (the sampled next actions differ)
    _, first_from_end = np.unique(indices[::-1], return_index=True)
    last = len(indices) - 1 - first_from_end
    assert np.allclose(buf.xa_buffer.priorities(indices[last]), (td[last] + 1e-6) ** 0.6,
                       rtol=1e-5)
    after = buf.cluster_stats()
    assert sum(c["priority_mass"] for c in after["clusters"].values()) != pytest.approx(200)


# ---------------------------------------------------------------------- SB3 equality
def _same_parameters(a, b) -> bool:
    pa, pb = a.policy.state_dict(), b.policy.state_dict()
    return pa.keys() == pb.keys() and all(torch.equal(pa[k], pb[k]) for k in pa)


@pytest.mark.parametrize(("xa", "sb3"), [(XADQN, DQN), (XASAC, SAC), (XATD3, TD3)])
def test_with_sb3_buffer_xa_classes_equal_sb3(xa, sb3):
    """With SB3's ReplayBuffer (no weights) the XA classes are SB3's, bit for bit."""
    build = _dqn if xa is XADQN else _continuous
    steps = 400 if xa is XADQN else 250
    models = []
    for cls in (xa, sb3):  # build and train one after the other: SB3 seeds global generators
        model = build(cls)
        assert type(model.replay_buffer) is ReplayBuffer
        models.append(model.learn(steps, log_interval=None))
    a, b = models
    assert a._n_updates == b._n_updates > 0
    assert _same_parameters(a, b)
    assert a.logger.name_to_value == b.logger.name_to_value


# ---------------------------------------------------------------------- buffer semantics
def test_timeouts_are_stored_non_terminal():
    """done by a time limit bootstraps; a real termination does not."""
    rng = np.random.default_rng(0)
    buf = _buffer(n_envs=3)
    obs, nxt, act, rew, _ = _step(rng, 3)
    infos = [{"TimeLimit.truncated": True}, {"TimeLimit.truncated": False}, {}]
    buf.add(obs, nxt, act, rew, np.array([True, True, False]), infos)
    assert buf.xa_buffer.terminated[:3].tolist() == [False, True, False]
    data = buf.sample(3)
    by_obs = {float(o[0]): float(d[0]) for o, d in zip(data.observations, data.dones,
                                                       strict=True)}
    assert by_obs[float(obs[1, 0])] == 1.0
    terminal = _buffer(handle_timeout_termination=False)
    terminal.add(obs[:1], nxt[:1], act[:1], rew[:1], np.array([True]), infos[:1])
    assert terminal.xa_buffer.terminated[:1].tolist() == [True]


def test_pendulum_time_limits_never_terminate():
    """Pendulum only ends by its time limit, so nothing is stored terminal."""
    model = _continuous(SAC, buffer_kwargs={"scheme": "none", "seed": 0}, learning_starts=500)
    model.learn(450)
    assert len(model.replay_buffer) == 450
    assert not model.replay_buffer.xa_buffer.terminated[:450].any()


def test_n_envs_two():
    """Two envs: rows of two transitions, in env order, labels read per env."""
    env = make_vec_env("CartPole-v1", n_envs=2, seed=0)
    model = _dqn(XADQN, env=env, buffer_kwargs={"scheme": "how", "seed": 0}, buffer_size=101)
    model.learn(300)
    buf = model.replay_buffer
    assert buf.n_envs == 2 and buf.buffer_size == 50 and buf.xa_buffer.capacity == 100
    assert buf.full and buf.size() == 50 and len(buf) == 100
    assert buf.pos == (model.num_timesteps // 2) % 50
    why = _buffer(n_envs=2, scheme="why")
    rng = np.random.default_rng(1)
    obs, nxt, act, rew, done = _step(rng, 2)
    why.add(obs, nxt, act, rew, done, [{"explanation": "x"}, {"explanation": ["y", "z"]}])
    assert _stored_sizes(why) == {"x": 1, "y": 1}
    assert np.array_equal(why.xa_buffer.obs[:2], obs)


def test_sample_matches_sb3_layout():
    """Fields, shapes and dtypes are those of SB3's ReplayBuffer for the same spaces."""
    rng = np.random.default_rng(0)
    cases = [(spaces.Box(-1, 1, (2, 3), np.float32), spaces.Box(-1, 1, (2,), np.float64)),
             (spaces.Discrete(5), spaces.Discrete(4)),
             (spaces.MultiDiscrete([3, 4]), spaces.MultiBinary(3))]
    for obs_space, act_space in cases:
        ours = _buffer(obs_space, act_space, n_envs=2)
        ref = ReplayBuffer(100, obs_space, act_space, device="cpu", n_envs=2)
        for _ in range(5):
            obs = np.stack([obs_space.sample() for _ in range(2)])
            nxt = np.stack([obs_space.sample() for _ in range(2)])
            act = np.stack([act_space.sample() for _ in range(2)])
            args = (obs, nxt, act, rng.random(2), np.array([False, True]), [{}, {}])
            ours.add(*args)
            ref.add(*args)
        a, b = ours.sample(7), ref.sample(7)
        for field in b._fields:
            x, y = getattr(a, field), getattr(b, field)
            if y is None:
                assert x is None
            else:
                assert (x.shape, x.dtype, x.device) == (y.shape, y.dtype, y.device), field
        assert a.weights.shape == (7, 1) and a.weights.dtype == torch.float32
        assert a.indices.shape == (7,)


def test_sample_normalises_like_sb3_and_draws_more_than_stored():
    """``env`` normalises obs and rewards; a batch larger than the buffer is drawn with
    replacement (as SB3 allows), with xaer's weights."""

    class Normaliser:
        def normalize_obs(self, obs):
            return obs * 2.0

        def normalize_reward(self, reward):
            return reward - 10.0

    rng = np.random.default_rng(0)
    buf = _buffer()
    for _ in range(5):
        buf.add(*_step(rng), [{}])
    stored = buf.xa_buffer.obs[:5]
    data = buf.sample(64, env=Normaliser())
    assert data.observations.shape == (64, 3) and len(np.unique(data.indices)) <= 5
    obs = data.observations.numpy()
    assert all(np.isclose(stored * 2.0, row).all(axis=1).any() for row in obs)
    assert (data.rewards.numpy() < -9.0).all()
    assert torch.all((data.weights > 0) & (data.weights <= 1))


def test_save_load_round_trip(tmp_path):
    """save_replay_buffer / load_replay_buffer keep the xaer state, RNG included: sampling
    after the reload continues exactly as it would have."""
    model = _dqn(buffer_kwargs={"scheme": "how", "seed": 3})
    model.learn(300)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = _dqn(buffer_kwargs={"scheme": "how", "seed": 99})
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    a, b = model.replay_buffer, other.replay_buffer
    assert b.cluster_stats() == a.cluster_stats()
    assert (b.pos, b.full, b.size(), len(b)) == (a.pos, a.full, a.size(), len(a))
    rng = np.random.default_rng(0)
    for _ in range(3):
        step = _step(rng, obs_dim=4)
        action = step[2] % 2
        a.add(*step[:2], action, *step[3:], [{}])
        b.add(*step[:2], action, *step[3:], [{}])
        x, y = a.sample(32), b.sample(32)
        assert np.array_equal(x.indices, y.indices)
        assert all(torch.equal(getattr(x, f), getattr(y, f))
                   for f in ("observations", "actions", "rewards", "dones", "weights"))
        td = rng.random(32)
        a.update_priorities(x.indices, td)
        b.update_priorities(y.indices, td)
    assert b.cluster_stats() == a.cluster_stats()
    clone = pickle.loads(pickle.dumps(b))
    assert np.array_equal(clone.sample(16).indices, b.sample(16).indices)


def test_seed_none_follows_the_models_seed():
    """Without a buffer seed, a model seeded alike gives the same buffer generator."""
    states = [_dqn(buffer_kwargs={"scheme": "none"}, seed=s).replay_buffer.xa_buffer
              .rng.bit_generator.state for s in (5, 5, 6)]
    assert states[0] == states[1] != states[2]


# ---------------------------------------------------------------------- bad input
def test_refuses_optimize_memory_usage():
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        _buffer(optimize_memory_usage=True)
    with pytest.raises(ValueError, match="optimize_memory_usage"):
        _dqn(buffer_kwargs={"scheme": "none"}, optimize_memory_usage=True)


def test_bad_options_are_clear_errors():
    with pytest.raises(ValueError, match="unknown scheme 'what'"):
        _buffer(scheme="what")
    with pytest.raises(ValueError, match="unknown eviction"):
        _buffer(eviction="sometimes")
    with pytest.raises(ValueError, match="Dict observation"):
        _buffer(spaces.Dict({"a": spaces.Box(0, 1, (2,))}))
    with pytest.raises(ValueError, match="Tuple"):
        _buffer(act_space=spaces.Tuple((spaces.Discrete(2),)))
    with pytest.raises(ValueError, match="explanation_key"):
        _buffer(explanation_key="")
    with pytest.raises(ValueError, match="n_envs"):
        _buffer(n_envs=0)
    with pytest.raises(TypeError, match="unexpected keyword"):
        _buffer(xii=3.0)


def test_missing_or_bad_explanation_is_a_clear_error_and_changes_nothing():
    with pytest.raises(ValueError, match=r"infos\[0\]\['explanation'\]"):
        _dqn(buffer_kwargs={"scheme": "why", "seed": 0}).learn(50)
    rng = np.random.default_rng(0)
    buf = _buffer(n_envs=2, scheme="how+why")
    buf.add(*_step(rng, 2), [{"explanation": "a"}, {"explanation": ("b",)}])
    state = pickle.dumps(buf)
    bad_infos = [
        [{"explanation": "a"}, {}],
        [{"explanation": "a"}, {"explanation": 7}],
        [{"explanation": "a"}, {"explanation": ()}],
        [{"explanation": "a"}],
    ]
    for infos in bad_infos:
        with pytest.raises(ValueError, match="explanation|infos"):
            buf.add(*_step(rng, 2), infos)
        assert (buf.pos, len(buf)) == (1, 2)
    assert pickle.dumps(buf) == state
    with pytest.raises(ValueError, match="empty"):
        _buffer().sample(4)
    with pytest.raises(NotImplementedError, match="sample"):
        buf._get_samples(np.zeros(2, dtype=np.int64))


def test_reset_empties_the_buffer():
    rng = np.random.default_rng(0)
    buf = _buffer(scheme="how")
    fresh = pickle.dumps(buf)
    buf.add(*_step(rng), [{}])
    buf.reset()
    assert (buf.pos, buf.full, len(buf)) == (0, False, 0)
    assert pickle.dumps(buf) == fresh


# ---------------------------------------------------------------------- evidence (slow)
CARTPOLE_ZOO = {"learning_rate": 2.3e-3, "batch_size": 64, "buffer_size": 100_000,
                "learning_starts": 1_000, "gamma": 0.99, "target_update_interval": 10,
                "train_freq": 256, "gradient_steps": 128, "exploration_fraction": 0.16,
                "exploration_final_eps": 0.04, "policy_kwargs": {"net_arch": [256, 256]}}


def _report(name, seconds, mean, std, episodes):
    print(f"\n{name}: mean eval return {mean:.2f} ± {std:.2f} over {episodes} episodes, "
          f"{seconds:.0f} s")


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["none", "how"])
def test_evidence_xadqn_cartpole(scheme):
    """XADQN with rl-zoo's CartPole DQN settings, 5e4 steps: mean eval return >= 475."""
    t0 = time.perf_counter()
    model = XADQN("MlpPolicy", "CartPole-v1", seed=0, device="cpu",
                  replay_buffer_class=XAReplayBuffer,
                  replay_buffer_kwargs={"scheme": scheme, "seed": 0}, **copy.deepcopy(CARTPOLE_ZOO))
    model.learn(50_000)
    env = Monitor(gym.make("CartPole-v1"))
    env.reset(seed=1_000)
    mean, std = evaluate_policy(model, env, n_eval_episodes=20, deterministic=True)
    _report(f"XADQN CartPole-v1 scheme={scheme}", time.perf_counter() - t0, mean, std, 20)
    assert mean >= 475


@pytest.mark.slow
def test_evidence_xasac_pendulum():
    """XASAC (PER, scheme "none") with rl-zoo's Pendulum SAC settings, 2e4 steps: >= -200."""
    t0 = time.perf_counter()
    model = XASAC("MlpPolicy", "Pendulum-v1", learning_rate=1e-3, seed=0, device="cpu",
                  replay_buffer_class=XAReplayBuffer,
                  replay_buffer_kwargs={"scheme": "none", "seed": 0})
    model.learn(20_000)
    env = Monitor(gym.make("Pendulum-v1"))
    env.reset(seed=1_000)
    mean, std = evaluate_policy(model, env, n_eval_episodes=20, deterministic=True)
    _report("XASAC Pendulum-v1", time.perf_counter() - t0, mean, std, 20)
    assert mean >= -200


GRID_DQN = {"learning_rate": 1e-4, "batch_size": 256, "buffer_size": 100_000,
            "learning_starts": 1_000, "gamma": 0.95, "target_update_interval": 1_000,
            "train_freq": 8, "gradient_steps": 2, "exploration_fraction": 0.1,
            "exploration_final_eps": 0.02, "policy_kwargs": {"net_arch": [256, 256]}}


@pytest.mark.slow
def test_evidence_xadqn_griddrive_how_why():
    """XADQN + how+why on GridDrive-Medium, 2e5 steps over 8 envs: well above random
    (whose mean return is about 0.7)."""
    t0 = time.perf_counter()
    env = make_vec_env(GRID, n_envs=8, seed=0)
    model = XADQN("MlpPolicy", env, seed=0, device="cpu", replay_buffer_class=XAReplayBuffer,
                  replay_buffer_kwargs={"scheme": "how+why", "seed": 0},
                  **copy.deepcopy(GRID_DQN))
    model.learn(200_000)
    eval_env = Monitor(gym.make(GRID))
    eval_env.reset(seed=1_000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=100, deterministic=True)
    _report("XADQN how+why GridDrive-Medium-v0", time.perf_counter() - t0, mean, std, 100)
    print(_stored_sizes(model.replay_buffer))
    assert mean >= 5.0


@pytest.mark.parametrize(("module", "missing", "extra"),
                         [("xaer.integrations.sb3", "stable_baselines3", "sb3"),
                          ("xaer.explainers.highway", "highway_env", "highway")])
def test_an_integration_without_its_extra_names_the_install_line(module, missing, extra):
    import subprocess
    import sys

    code = (f"import sys; sys.modules[{missing!r}] = None\n"
            f"try:\n    import {module}\nexcept ImportError as e:\n    print(type(e).__name__, e)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.startswith("ImportError ") and f'pip install "xaer[{extra}]"' in out
    assert f'pip install -e ".[{extra}]"' in out


# ---------------------------------------------------------------------- safe files


def _saved_arrays(path):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    return json.loads(str(arrays.pop("__meta__"))), arrays


def _resave(path, meta, arrays):
    """Write a buffer file as a crafter would, with its SHA-256 recomputed."""
    from xaer.replay.base import _digest

    meta = {k: v for k, v in meta.items() if k != "sha256"}
    meta["sha256"] = _digest(meta, arrays)
    np.savez(path, __meta__=np.array(json.dumps(meta)), **arrays)


@pytest.mark.parametrize("scheme,env", [("how", "CartPole-v1"), ("how+why", GRID)])
def test_a_checked_npz_round_trip(tmp_path, scheme, env):
    """buffer.save / buffer.load (and the XA algorithms' save_replay_buffer and
    load_replay_buffer to a path ending in .npz): xaer's checked file, no pickle; the
    buffer samples on exactly as it would have."""
    model = _dqn(env=env, buffer_kwargs={"scheme": scheme, "seed": 3}, buffer_size=256)
    model.learn(400)
    model.save_replay_buffer(tmp_path / "buffer.npz")
    other = _dqn(env=env, buffer_kwargs={"scheme": scheme, "seed": 99}, buffer_size=256)
    other.load_replay_buffer(tmp_path / "buffer.npz")
    a, b = model.replay_buffer, other.replay_buffer
    assert b.cluster_stats() == a.cluster_stats()
    assert (b.pos, b.full, b.size(), len(b)) == (a.pos, a.full, a.size(), len(a))
    assert np.array_equal(a.sample(32).indices, b.sample(32).indices)


def _saved_buffer(tmp_path):
    model = _dqn(buffer_kwargs={"scheme": "how", "seed": 3})
    model.learn(300)
    model.replay_buffer.save(tmp_path / "buffer.npz")
    return tmp_path / "buffer.npz"


@pytest.mark.parametrize("edit,message", [
    ("bit", "Bad CRC-32 for file 'obs.npy'"),           # in the file: the zip's CRC
    ("array-bit", "fails its SHA-256 check"),            # in the array, the CRC rewritten
    ("obs", r"stored obs lies outside the observation space"),
    ("pos-5", r"pos must be an integer in \[0, 1000\), got -5"),
    ("pos1e9", r"pos must be an integer in \[0, 1000\), got 1000000000"),
    ("pos-1", r"pos 299 and full false mean at most 299 transitions, but it stores 300"),
    ("full", r"full must be true or false, got 'yes'"),
    ("pickle", r"array obs has dtype object"),
])
def test_a_crafted_or_damaged_npz_is_refused(tmp_path, edit, message):
    """A flipped bit (caught by the SHA-256), and files crafted with their checksum
    recomputed: an observation of 1e30 in CartPole's bounded box, pos −5 or 10^9 or one
    short of what is stored, full not a boolean, an object array (a pickle that would run code):
    each a BufferStateError naming it, the buffer unchanged, no code run."""
    from xaer.replay.base import BufferStateError

    path = _saved_buffer(tmp_path)
    meta, arrays = _saved_arrays(path)
    sb3 = meta["extra"]["sb3"]
    if edit == "bit":
        data = bytearray(path.read_bytes())
        start = data.index(arrays["obs"].tobytes()[:64])
        data[start + 41] ^= 0x08
        path.write_bytes(bytes(data))
    elif edit == "array-bit":
        arrays["obs"] = arrays["obs"].copy()
        arrays["obs"].view(np.uint8)[41] ^= 0x08
        np.savez(path, __meta__=np.array(json.dumps(meta)), **arrays)
    elif edit == "obs":
        arrays["obs"] = arrays["obs"].copy()
        arrays["obs"][0, 0] = 1e30
        _resave(path, meta, arrays)
    elif edit == "pickle":
        marker = tmp_path / "ran"
        arrays["obs"] = np.array([RunsCode(marker)] * len(arrays["obs"]), dtype=object)
        np.savez(path, __meta__=np.array(json.dumps(meta)), allow_pickle=True, **arrays)
    else:
        sb3.update({"pos-5": {"pos": -5}, "pos1e9": {"pos": 10**9},
                    "pos-1": {"pos": sb3["pos"] - 1}, "full": {"full": "yes"}}[edit])
        _resave(path, meta, arrays)
    buf = _dqn(buffer_kwargs={"scheme": "how", "seed": 3}).replay_buffer
    core, before = buf.xa_buffer, pickle.dumps(buf.xa_buffer.state_dict())
    with pytest.raises(BufferStateError, match=message):
        buf.load(path)
    assert buf.xa_buffer is core and pickle.dumps(core.state_dict()) == before
    assert (buf.pos, buf.full) == (0, False)
    assert not (tmp_path / "ran").exists()


class RunsCode:
    """Unpickling this runs code: what a hostile buffer file would hold."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').close()",))

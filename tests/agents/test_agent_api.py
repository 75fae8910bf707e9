"""The shared agent protocol: make_agent, option checking, bad input, exact resume."""

import pickle

import numpy as np
import pytest
import torch
from gymnasium import spaces

from xaer.agents import AGENTS, DEFAULTS, Agent, make_agent
from xaer.replay.uniform import ReplayBuffer

BOX_OBS = spaces.Box(-1.0, 1.0, (2, 3), np.float32)  # multi-dimensional observations flatten
SPACES = {
    "dqn": (BOX_OBS, spaces.Discrete(4)),
    "td3": (BOX_OBS, spaces.Box(-1.0, 1.0, (2,), np.float32)),
    "sac": (BOX_OBS, spaces.Box(-1.0, 1.0, (2,), np.float32)),
}
SMALL = {
    "dqn": {"hidden_sizes": (16,), "epsilon_decay_steps": 200, "target_update_interval": 40},
    "td3": {"hidden_sizes": (16,), "random_steps": 60, "tau": 0.05},
    "sac": {"hidden_sizes": (16,), "random_steps": 30, "tau": 0.05},
}


def small(algo: str, seed: int = 0, **options) -> Agent:
    return make_agent(algo, *SPACES[algo], seed=seed, **{**SMALL[algo], **options})


def test_registry_and_spec_defaults() -> None:
    assert set(AGENTS) == set(DEFAULTS) == {"dqn", "td3", "sac"}
    dqn, td3, sac = DEFAULTS["dqn"], DEFAULTS["td3"], DEFAULTS["sac"]
    assert dqn["hidden_sizes"] == (256, 256) and dqn["num_atoms"] == 21
    assert (dqn["v_min"], dqn["v_max"]) == (-1.0, 32.0)
    assert dqn["dueling"] and dqn["double_q"] and dqn["distributional"]
    assert (dqn["gamma"], dqn["learning_rate"], dqn["target_update_interval"]) == (0.99, 5e-4, 500)
    assert (dqn["epsilon_start"], dqn["epsilon_end"], dqn["epsilon_decay_steps"]) == (
        1.0, 0.02, 10_000)
    assert td3["hidden_sizes"] == (400, 300) and td3["gamma"] == 0.999
    assert (td3["actor_learning_rate"], td3["critic_learning_rate"]) == (1e-3, 1e-3)
    assert (td3["exploration_noise"], td3["target_noise"], td3["target_noise_clip"]) == (
        0.1, 0.2, 0.5)
    assert sac["hidden_sizes"] == (256, 256) and sac["tau"] == 1e-4
    assert sac["initial_alpha"] == 1.0 and sac["target_entropy"] == "auto"
    assert all(d["batch_size"] == 256 for d in DEFAULTS.values())
    with pytest.raises(TypeError):
        DEFAULTS["dqn"]["gamma"] = 0.5  # read-only


def test_unknown_algorithm_and_option() -> None:
    with pytest.raises(ValueError, match=r"unknown algorithm 'ppo'; choose one of dqn, td3, sac"):
        make_agent("ppo", *SPACES["dqn"])
    with pytest.raises(ValueError, match=r"unknown dqn option\(s\) 'lr'.*valid options:"):
        make_agent("dqn", *SPACES["dqn"], lr=1e-3)
    with pytest.raises(TypeError, match="dqn option 'dueling' must be a bool"):
        make_agent("dqn", *SPACES["dqn"], dueling="yes")
    with pytest.raises(TypeError, match="td3 option 'policy_delay' must be an int"):
        make_agent("td3", *SPACES["td3"], policy_delay=1.5)
    with pytest.raises(ValueError, match="hidden_sizes"):
        make_agent("sac", *SPACES["sac"], hidden_sizes=[64, 0])
    with pytest.raises(ValueError, match="gamma must be in"):
        make_agent("sac", *SPACES["sac"], gamma=1.5)
    with pytest.raises(ValueError, match="v_min must be < v_max"):
        make_agent("dqn", *SPACES["dqn"], v_min=3.0, v_max=1.0)
    with pytest.raises(ValueError, match="unknown device 'gpu0'"):
        make_agent("dqn", *SPACES["dqn"], device="gpu0")
    with pytest.raises(ValueError, match="xaer's agents run on cpu or cuda"):
        make_agent("dqn", *SPACES["dqn"], device="meta")
    with pytest.raises(ValueError, match="seed"):
        make_agent("dqn", *SPACES["dqn"], seed=-1)
    with pytest.raises(TypeError, match="target_entropy"):
        make_agent("sac", *SPACES["sac"], target_entropy="high")
    # Values read back from YAML/JSON are accepted: lists for tuples, 5.0 for 5.
    agent = make_agent("dqn", *SPACES["dqn"], hidden_sizes=[8, 8], target_update_interval=5.0)
    assert agent.config["hidden_sizes"] == (8, 8) and agent.config["target_update_interval"] == 5


def test_spaces_that_do_not_fit() -> None:
    box, disc = spaces.Box(-1.0, 1.0, (2,)), spaces.Discrete(3)
    with pytest.raises(TypeError, match="dqn needs a Discrete action space"):
        make_agent("dqn", BOX_OBS, box)
    for algo in ("td3", "sac"):
        with pytest.raises(TypeError, match=f"{algo} needs a Box action space"):
            make_agent(algo, BOX_OBS, disc)
        with pytest.raises(ValueError, match="finite action bounds"):
            make_agent(algo, BOX_OBS, spaces.Box(-np.inf, np.inf, (2,)))
    with pytest.raises(TypeError, match="Box observation space"):
        make_agent("dqn", spaces.Dict({"a": box}), disc)
    with pytest.raises(ValueError, match="starting at 0"):
        make_agent("dqn", BOX_OBS, spaces.Discrete(3, start=1))


@pytest.mark.parametrize("algo", ["dqn", "td3", "sac"])
def test_bad_observations_and_batches(algo: str) -> None:
    agent = small(algo)
    with pytest.raises(ValueError, match=r"obs must have shape \(N, 2, 3\), got \(2, 3\)"):
        agent.act(np.zeros((2, 3), np.float32), 0)
    obs = np.zeros((4, 2, 3), np.float32)
    good = {
        "obs": obs, "action": agent.act(obs, 10**6), "reward": np.zeros(4),
        "next_obs": obs, "terminated": np.zeros(4, bool), "weights": np.ones(4),
    }
    agent.learn(good, step=0)
    with pytest.raises(ValueError, match="lacks field"):
        agent.learn({k: v for k, v in good.items() if k != "reward"}, step=0)
    with pytest.raises(ValueError, match=r"reward must have shape \(4,\)"):
        agent.learn({**good, "reward": np.zeros(3)}, step=0)
    with pytest.raises(ValueError, match="next_obs must have shape"):
        agent.learn({**good, "next_obs": np.zeros((4, 6))}, step=0)
    with pytest.raises(ValueError, match="action"):
        agent.learn({**good, "action": good["action"][:3]}, step=0)
    before = agent.state_dict()
    bad_obs = obs.copy()
    bad_obs[1, 0, 2] = np.nan
    with pytest.raises(ValueError, match="batch obs contains NaN"):
        agent.learn({**good, "obs": bad_obs}, step=0)
    with pytest.raises(ValueError, match="batch reward contains NaN"):
        agent.learn({**good, "reward": np.array([0.0, np.inf, 0.0, 0.0])}, step=0)
    after = agent.state_dict()
    for name, net in before["networks"].items():
        for key, value in net.items():
            assert torch.equal(value, after["networks"][name][key])


def test_dqn_action_out_of_range() -> None:
    agent = small("dqn")
    obs = np.zeros((2, 2, 3), np.float32)
    b = {"obs": obs, "action": np.array([0, 4]), "reward": np.zeros(2),
         "next_obs": obs, "terminated": np.zeros(2, bool), "weights": np.ones(2)}
    with pytest.raises(ValueError, match=r"outside Discrete\(4\)"):
        agent.learn(b, step=0)
    with pytest.raises(ValueError, match="integers"):
        agent.learn({**b, "action": np.array([0.0, 1.0])}, step=0)


def run_steps(agent: Agent, buffer: ReplayBuffer, env_rng: np.random.Generator, start: int,
              n: int) -> list[np.ndarray]:
    """A tiny loop (4 fake envs) recording every action and TD error."""
    out = []
    obs = env_rng.uniform(-1, 1, (4, 2, 3)).astype(np.float32)
    for step in range(start, start + n * 4, 4):
        actions = agent.act(obs, step)
        next_obs = env_rng.uniform(-1, 1, (4, 2, 3)).astype(np.float32)
        buffer.add(obs, actions, env_rng.normal(size=4).astype(np.float32), next_obs,
                   env_rng.random(4) < 0.1)
        obs = next_obs
        out.append(np.asarray(actions, np.float64).ravel())
        out.append(agent.learn(buffer.sample(4), step))
    return out


@pytest.mark.parametrize(
    ("algo", "options"),
    [("dqn", {}), ("dqn", {"precision": "bf16"}), ("dqn", {"learner": "autograd"}),
     ("dqn", {"activation": "tanh", "head_hidden": (16,)}),
     ("dqn", {"activation": "tanh", "head_hidden": (16,), "precision": "bf16"}),
     ("td3", {}), ("sac", {}), ("td3", {"precision": "bf16"}), ("sac", {"precision": "bf16"})],
)
def test_state_dict_round_trip_continues_exactly(algo: str, options: dict) -> None:
    obs_space, act_space = SPACES[algo]
    agent = small(algo, **options)
    buffer = ReplayBuffer(obs_space, act_space, 256, seed=1)
    env_rng = np.random.default_rng(2)
    run_steps(agent, buffer, env_rng, 0, 20)
    state = pickle.loads(pickle.dumps(agent.state_dict()))
    buffer_state, env_state = buffer.state_dict(), env_rng.bit_generator.state

    reference = run_steps(agent, buffer, env_rng, 80, 30)

    resumed = small(algo, seed=7, **options)  # a different seed: the state overrides all
    resumed.load_state_dict(state)
    buffer.load_state_dict(buffer_state)
    env_rng.bit_generator.state = env_state
    again = run_steps(resumed, buffer, env_rng, 80, 30)
    for x, y in zip(reference, again, strict=True):
        np.testing.assert_array_equal(x, y)
    for name, module in agent._modules().items():
        for p, q in zip(module.state_dict().values(),
                        resumed._modules()[name].state_dict().values(), strict=True):
            assert torch.equal(p, q)


def test_state_saved_before_an_option_existed_loads_with_its_default() -> None:
    """A state saved by an older version lacks the options added since; their defaults
    reproduce what that agent did, so it loads. Another value of such an option does not."""
    agent = small("dqn")
    old = agent.state_dict()
    for name in ("activation", "head_hidden", "learner"):
        del old["config"][name]
    twin = small("dqn", seed=4)
    twin.load_state_dict(old)
    assert twin.config == agent.config
    with pytest.raises(ValueError, match="different hyperparameters: activation"):
        small("dqn", activation="tanh").load_state_dict(old)


def test_saved_state_is_a_copy() -> None:
    agent = small("dqn")
    state = agent.state_dict()
    saved = state["networks"]["q_net"]["torso.0.weight"].clone()
    obs = np.zeros((4, 2, 3), np.float32)
    agent.learn({"obs": obs, "action": np.arange(4), "reward": np.ones(4), "next_obs": obs,
                 "terminated": np.zeros(4, bool), "weights": np.ones(4)}, step=0)
    assert torch.equal(state["networks"]["q_net"]["torso.0.weight"], saved)


def test_corrupt_or_mismatched_state_is_rejected_and_changes_nothing() -> None:
    agent = small("dqn")
    good = agent.state_dict()
    before = agent.state_dict()
    with pytest.raises(ValueError, match="missing"):
        agent.load_state_dict({k: v for k, v in good.items() if k != "networks"})
    with pytest.raises(ValueError, match="is for 'sac'"):
        agent.load_state_dict({**good, "algo": "sac"})
    with pytest.raises(ValueError, match="different hyperparameters: gamma"):
        agent.load_state_dict({**good, "config": {**good["config"], "gamma": 0.5}})
    broken = pickle.loads(pickle.dumps(good))
    broken["networks"]["q_net"]["torso.0.weight"] = torch.zeros(3, 3)
    other = small("dqn", seed=3).state_dict()
    broken["networks"]["target_net"] = other["networks"]["target_net"]
    with pytest.raises(ValueError, match="corrupt or incompatible agent state"):
        agent.load_state_dict(broken)
    with pytest.raises(ValueError, match="mapping"):
        agent.load_state_dict([1, 2])
    after = agent.state_dict()
    for name in ("q_net", "target_net"):
        for key, value in before["networks"][name].items():
            assert torch.equal(value, after["networks"][name][key])
    assert after["numpy_rng"] == before["numpy_rng"]


def test_num_threads_option_is_explicit() -> None:
    threads = torch.get_num_threads()
    small("dqn")
    assert torch.get_num_threads() == threads
    try:
        make_agent("dqn", *SPACES["dqn"], num_threads=threads + 1, hidden_sizes=(8,))
        assert torch.get_num_threads() == threads + 1
    finally:
        torch.set_num_threads(threads)
    with pytest.raises(ValueError, match="num_threads"):
        make_agent("dqn", *SPACES["dqn"], num_threads=0)


def test_building_an_agent_leaves_global_torch_rng_alone() -> None:
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    small("sac")
    torch.testing.assert_close(torch.rand(3), expected)
    a, b = small("td3", seed=5), small("td3", seed=5)
    for p, q in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        assert torch.equal(p, q)


def test_cuda_without_cuda_is_one_clear_error() -> None:
    """On a machine or torch without CUDA, ``device="cuda"`` names what is missing."""
    if torch.cuda.is_available():
        pytest.skip("a CUDA GPU is visible here")
    match = "built without CUDA" if torch.version.cuda is None else "no CUDA GPU is visible"
    with pytest.raises(ValueError, match=rf"device 'cuda:0': .*{match}"):
        make_agent("sac", *SPACES["sac"], device="cuda:0")

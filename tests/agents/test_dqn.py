"""DQN: the distributional projection by hand, each Rainbow switch, bootstrapping, IS weights,
target copies and exploration."""

from collections.abc import Callable

import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch.nn import functional as F

from xaer.agents import DQNAgent, make_agent, project_distribution
from xaer.agents.dqn_fused import unsupported
from xaer.agents.networks import QNetwork

OBS = spaces.Box(-1.0, 1.0, (4,), np.float32)
ACT = spaces.Discrete(3)


def batch(n: int = 8, seed: int = 0, **fields):
    rng = np.random.default_rng(seed)
    out = {
        "obs": rng.uniform(-1, 1, (n, 4)).astype(np.float32),
        "action": rng.integers(0, 3, n),
        "reward": rng.uniform(-1, 1, n).astype(np.float32),
        "next_obs": rng.uniform(-1, 1, (n, 4)).astype(np.float32),
        "terminated": np.zeros(n, dtype=bool),
        "weights": np.ones(n, dtype=np.float32),
    }
    out.update(fields)
    return out


def small(**kw) -> DQNAgent:
    kw.setdefault("hidden_sizes", (16, 16))
    return make_agent("dqn", OBS, ACT, seed=kw.pop("seed", 0), **kw)


def constant_q(agent: DQNAgent, online: list[float], target: list[float]) -> None:
    """Make Q(s, a) independent of s: zero output weights, biases = the given action values."""
    with torch.no_grad():
        for net, values in ((agent.q_net, online), (agent.target_net, target)):
            net.advantage.weight.zero_()
            net.advantage.bias.copy_(torch.tensor(values))


# ---- projection ---------------------------------------------------------------------------
def test_projection_hand_computed() -> None:
    support = torch.tensor([0.0, 1.0, 2.0])
    probs = torch.tensor([[0.2, 0.3, 0.5]] * 4)
    reward = torch.tensor([0.5, 0.5, 5.0, -3.0])
    discount = torch.tensor([0.5, 0.0, 0.5, 0.5])
    out = project_distribution(probs, reward, discount, support)
    expected = torch.tensor(
        [
            # shifted atoms 0.5, 1.0, 1.5: 0.2 split 0.1/0.1; 0.3 onto atom 1; 0.5 split 0.25/0.25
            [0.1, 0.65, 0.25],
            # terminal: every atom at 0.5, split evenly between atoms 0 and 1
            [0.5, 0.5, 0.0],
            # clipped above and below the support
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
        ]
    )
    torch.testing.assert_close(out, expected)


def test_projection_on_paper_support_preserves_mass_and_mean() -> None:
    support = torch.linspace(-1.0, 32.0, 21)
    gen = torch.Generator().manual_seed(0)
    probs = torch.softmax(torch.randn(64, 21, generator=gen), dim=1)
    reward = torch.rand(64, generator=gen) * 0.5
    discount = torch.full((64,), 0.99)
    out = project_distribution(probs, reward, discount, support)
    torch.testing.assert_close(out.sum(1), torch.ones(64))
    assert (out >= 0).all()
    # Linear interpolation between neighbours keeps the mean when nothing is clipped.
    shifted = reward[:, None] + 0.99 * support[None, :]
    inside = ((shifted >= -1) & (shifted <= 32)).all(1)
    torch.testing.assert_close(
        (out @ support)[inside], (probs * shifted).sum(1)[inside], rtol=0, atol=1e-4
    )


def test_projection_matches_the_dense_formula() -> None:
    """The scatter over the two neighbouring atoms equals the O(K²) definition
    Σ_j p_j · max(0, 1 − |b_j − i|), on rewards that clip, terminal steps and atoms hit exactly."""
    support = torch.linspace(-1.0, 32.0, 21)
    gen = torch.Generator().manual_seed(1)
    probs = torch.softmax(3 * torch.randn(512, 21, generator=gen), dim=1)
    reward = torch.randn(512, generator=gen) * 10
    reward[:64] = torch.round(reward[:64])  # lands on atoms (spacing 1.65) now and then
    discount = torch.where(torch.rand(512, generator=gen) < 0.2, 0.0, 0.99)
    discount[64:128] = 1.0
    out = project_distribution(probs, reward, discount, support)
    delta = 33.0 / 20
    position = ((reward[:, None] + discount[:, None] * support).clamp(-1.0, 32.0) + 1.0) / delta
    share = (1 - (position[:, :, None] - torch.arange(21.0)).abs()).clamp(min=0)
    dense = (probs[:, :, None] * share).sum(1)
    torch.testing.assert_close(out, dense, rtol=0, atol=1e-6)
    torch.testing.assert_close(out.sum(1), torch.ones(512))


# ---- switches -----------------------------------------------------------------------------
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("distributional", [False, True])
def test_switches_build_the_right_network(dueling: bool, distributional: bool) -> None:
    agent = small(dueling=dueling, distributional=distributional)
    out = agent.q_net(torch.zeros(2, 4))
    assert out.shape == (2, 3, 21 if distributional else 1)
    assert (agent.q_net.value is not None) == dueling
    assert agent.q_values(np.zeros((2, 4), np.float32)).shape == (2, 3)


@pytest.mark.parametrize(
    ("double_q", "terminated", "expected"),
    [
        # online argmax is action 0 (Q' = 0 there); target argmax action 1 (Q' = 5)
        (True, False, 1.0 + 0.5 * 0.0),
        (False, False, 1.0 + 0.5 * 5.0),
        (True, True, 1.0),
        (False, True, 1.0),
    ],
)
def test_double_q_and_terminal_bootstrap(double_q: bool, terminated: bool, expected: float) -> None:
    agent = small(dueling=False, distributional=False, double_q=double_q, gamma=0.5)
    constant_q(agent, online=[1.0, 0.0, 0.0], target=[0.0, 5.0, 2.0])
    b = batch(6, action=np.ones(6, np.int64), reward=np.ones(6, np.float32),
              terminated=np.full(6, terminated))
    td = agent.learn(b, step=0)
    assert td.dtype == np.float64 and td.shape == (6,)
    # Q_online(s, 1) = 0, so |δ| = the target itself.
    np.testing.assert_allclose(td, expected, rtol=1e-6)


def test_truncated_transitions_bootstrap_from_next_obs() -> None:
    """A truncated step is stored with terminated=False and its real final observation, so it
    bootstraps exactly like a mid-episode step; only terminated=True cuts the bootstrap."""
    agent = small(dueling=False, distributional=False, gamma=0.5)
    constant_q(agent, online=[1.0, 0.0, 0.0], target=[3.0, 5.0, 2.0])
    term = np.array([False, True, False, True])
    b = batch(4, action=np.ones(4, np.int64), reward=np.zeros(4, np.float32), terminated=term)
    np.testing.assert_allclose(agent.learn(b, step=0), [1.5, 0.0, 1.5, 0.0], rtol=1e-6)


@pytest.mark.parametrize("double_q", [False, True])
def test_distributional_td_error_is_per_sample_cross_entropy(double_q: bool) -> None:
    agent = small(double_q=double_q, gamma=0.9)
    b = batch(16, terminated=np.arange(16) % 4 == 0)
    obs, next_obs = torch.from_numpy(b["obs"]), torch.from_numpy(b["next_obs"])
    rows = torch.arange(16)
    with torch.no_grad():
        target_probs = torch.softmax(agent.target_net(next_obs), -1)
        chooser = agent.q_net(next_obs) if double_q else agent.target_net(next_obs)
        next_action = (torch.softmax(chooser, -1) @ agent.support).argmax(1)
        discount = 0.9 * (1.0 - torch.from_numpy(b["terminated"]).float())
        target = project_distribution(
            target_probs[rows, next_action], torch.from_numpy(b["reward"]), discount,
            agent.support,
        )
        logits = agent.q_net(obs)[rows, torch.from_numpy(b["action"])]
        expected = -(target * F.log_softmax(logits, -1)).sum(-1)
    np.testing.assert_allclose(agent.learn(b, step=0), expected.numpy(), rtol=1e-5)
    assert set(agent.metrics) == {"loss", "q_mean", "td_error_mean", "epsilon"}


# ---- importance weights -------------------------------------------------------------------
def grads(agent: DQNAgent) -> list[torch.Tensor]:
    return [p.grad.clone() for p in agent.q_net.parameters()]


@pytest.mark.parametrize("distributional", [False, True])
def test_loss_is_weighted_by_importance_weights(distributional: bool) -> None:
    kw = {"distributional": distributional, "max_grad_norm": 0.0}
    w = np.random.default_rng(3).uniform(0.1, 1.0, 8).astype(np.float32)
    a, b = small(**kw), small(**kw)
    a.learn(batch(8, weights=w), step=0)
    b.learn(batch(8, weights=2 * w), step=0)
    for ga, gb in zip(grads(a), grads(b), strict=True):
        torch.testing.assert_close(gb, 2 * ga, rtol=1e-6, atol=1e-9)

    # A one-hot weight vector gives the gradient of that sample's loss alone (divided by B).
    onehot = np.zeros(8, np.float32)
    onehot[5] = 1.0
    c, d = small(**kw), small(**kw)
    c.learn(batch(8, weights=onehot), step=0)
    only = {k: v[5:6] for k, v in batch(8).items()}
    d.learn(only, step=0)
    for gc, gd in zip(grads(c), grads(d), strict=True):
        torch.testing.assert_close(gc, gd / 8, rtol=1e-5, atol=1e-8)

    # Zero weights: no gradient at all, so Adam leaves the parameters unchanged.
    e = small(**kw)
    before = [p.clone() for p in e.q_net.parameters()]
    e.learn(batch(8, weights=np.zeros(8, np.float32)), step=0)
    for p, q in zip(before, e.q_net.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


def test_missing_weights_mean_uniform() -> None:
    a, b = small(), small()
    np.testing.assert_array_equal(
        a.learn({**batch(8), "weights": None}, step=0), b.learn(batch(8), step=0)
    )


def autograd_gradients(
    agent: DQNAgent,
    b: dict,
    logits: Callable[[QNetwork, torch.Tensor], torch.Tensor] = QNetwork.__call__,
) -> list[torch.Tensor]:
    """The gradient of the weighted loss written plainly with autograd and ``logits(net, x)``
    (default: the module's forward), the definition both learners must equal."""
    c = agent.config
    obs, next_obs = torch.from_numpy(b["obs"]), torch.from_numpy(b["next_obs"])
    action, rows = torch.from_numpy(b["action"]), torch.arange(len(b["obs"]))
    reward, weights = torch.from_numpy(b["reward"]), torch.from_numpy(b["weights"])
    discount = c["gamma"] * (1.0 - torch.from_numpy(b["terminated"]).float())
    with torch.no_grad():
        target_all = logits(agent.target_net, next_obs)
        chooser = logits(agent.q_net, next_obs) if c["double_q"] else target_all
        if c["distributional"]:
            next_action = (torch.softmax(chooser, -1) @ agent.support).argmax(1)
            target = project_distribution(torch.softmax(target_all[rows, next_action], -1),
                                          reward, discount, agent.support)
        else:
            next_action = chooser.squeeze(-1).argmax(1)
            target = reward + discount * target_all[rows, next_action].squeeze(-1)
    out = logits(agent.q_net, obs)[rows, action]
    if c["distributional"]:
        per_sample = -(target * F.log_softmax(out, -1)).sum(-1)
    else:
        per_sample = F.smooth_l1_loss(out.squeeze(-1), target, reduction="none")
    agent.q_net.zero_grad()
    (weights * per_sample).mean().backward()
    return grads(agent)


@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("double_q", [False, True])
@pytest.mark.parametrize("distributional", [False, True])
def test_hand_written_gradient_equals_autograd(dueling, double_q, distributional) -> None:
    kw = {"dueling": dueling, "double_q": double_q, "distributional": distributional,
          "max_grad_norm": 0.0, "hidden_sizes": (32, 16, 8), "v_min": -3.0, "v_max": 3.0}
    w = np.random.default_rng(4).uniform(0.1, 1.0, 64).astype(np.float32)
    b = batch(64, seed=5, weights=w, reward=np.random.default_rng(6).uniform(-2, 2, 64)
              .astype(np.float32), terminated=np.arange(64) % 5 == 0)
    manual, reference = small(**kw), small(**kw)
    with torch.no_grad():  # a target network different from the online one
        for p in reference.target_net.parameters():
            p.add_(0.1 * torch.randn_like(p))
    manual.target_net.load_state_dict(reference.target_net.state_dict())
    expected = autograd_gradients(reference, b)
    manual.learn(b, step=0)
    for got, want in zip(grads(manual), expected, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)


def test_bf16_gradient_is_close_to_fp32() -> None:
    """bf16 keeps 8 significant bits in the matrix products: the gradient agrees with float32's
    to a few parts in a hundred (the first layer sees bf16-rounded observations)."""
    b = batch(256, seed=7, terminated=np.arange(256) % 7 == 0)
    fp32, bf16 = small(max_grad_norm=0.0), small(max_grad_norm=0.0, precision="bf16")
    fp32.learn(b, step=0)
    bf16.learn(b, step=0)
    for g32, g16 in zip(grads(fp32), grads(bf16), strict=True):
        assert g16.dtype == torch.float32
        cosine = F.cosine_similarity(g32.flatten(), g16.flatten(), dim=0)
        assert cosine > 0.998
        assert (g16 - g32).norm() <= 0.06 * g32.norm()


# ---- target network and exploration -------------------------------------------------------
def test_hard_target_copy_every_interval_env_steps() -> None:
    agent = small(target_update_interval=500)
    initial = [p.clone() for p in agent.target_net.parameters()]

    def same(x, y) -> bool:
        return all(torch.equal(p, q) for p, q in zip(x, y, strict=True))

    for step in (64, 128, 499):
        agent.learn(batch(8, seed=step), step=step)
    assert same(initial, agent.target_net.parameters())
    assert not same(agent.q_net.parameters(), agent.target_net.parameters())
    agent.learn(batch(8), step=512)  # crossed 500: copied after this gradient step
    assert same(agent.q_net.parameters(), agent.target_net.parameters())
    agent.learn(batch(8), step=576)  # same period: no copy
    assert not same(agent.q_net.parameters(), agent.target_net.parameters())
    agent.learn(batch(8), step=1000)
    assert same(agent.q_net.parameters(), agent.target_net.parameters())


def test_epsilon_schedule_paper_defaults() -> None:
    agent = make_agent("dqn", OBS, ACT)
    assert agent.epsilon(0) == 1.0
    assert agent.epsilon(5_000) == pytest.approx(0.51)
    assert agent.epsilon(10_000) == pytest.approx(0.02)
    assert agent.epsilon(10**7) == pytest.approx(0.02)


def test_act_explores_at_epsilon_and_is_greedy_when_deterministic() -> None:
    agent = small()
    with torch.no_grad():  # distributional: make action 2 have the highest expected value
        agent.q_net.advantage.weight.zero_()
        agent.q_net.advantage.bias.zero_()
        agent.q_net.advantage.bias.view(3, 21)[2, -1] = 10.0
    obs = np.zeros((4000, 4), np.float32)
    greedy = agent.act(obs, step=0, deterministic=True)
    assert greedy.dtype == np.int64 and (greedy == 2).all()
    state = agent.np_random.bit_generator.state
    agent.act(obs[:3], step=0, deterministic=True)
    assert agent.np_random.bit_generator.state == state  # greedy draws nothing
    # At step 5000 ε = 0.51: a fraction 0.51 · 2/3 of actions differ from the greedy one.
    acts = agent.act(obs, step=5_000)
    assert acts.shape == (4000,) and acts.dtype == np.int64
    assert np.mean(acts != 2) == pytest.approx(0.51 * 2 / 3, abs=0.03)
    assert set(np.unique(agent.act(obs, step=0))) == {0, 1, 2}


# ---- precision ----------------------------------------------------------------------------
def test_precision_option_is_checked() -> None:
    assert small().config["precision"] == "fp32"
    with pytest.raises(ValueError, match=r"dqn precision must be one of fp32, bf16, got 'fp16'"):
        small(precision="fp16")


@pytest.mark.parametrize("distributional", [False, True])
def test_bf16_learns_like_fp32_with_float32_state(distributional: bool) -> None:
    """bf16 autocast changes only the matrix products' rounding: TD errors and gradients agree
    with fp32 to bf16 accuracy, and weights, gradients and Adam's moments stay float32."""
    b = batch(64, terminated=np.arange(64) % 5 == 0)
    fp32, bf16 = small(distributional=distributional), small(distributional=distributional,
                                                                 precision="bf16")
    td32, td16 = fp32.learn(b, step=0), bf16.learn(b, step=0)
    assert td16.dtype == np.float64 and td16.shape == (64,) and np.isfinite(td16).all()
    np.testing.assert_allclose(td16, td32, rtol=0.03, atol=0.01)
    for p32, p16 in zip(fp32.q_net.parameters(), bf16.q_net.parameters(), strict=True):
        assert p16.dtype == p16.grad.dtype == torch.float32
        cosine = F.cosine_similarity(p32.grad.flatten(), p16.grad.flatten(), dim=0)
        assert cosine > 0.98  # the same gradient direction, up to bf16 rounding
    moments = [s["exp_avg"] for s in bf16.optimizer.state.values()]
    assert moments and all(m.dtype == torch.float32 for m in moments)
    with torch.no_grad():
        assert bf16.q_values(b["obs"]).dtype == np.float32


# ---- network options and the two learners -------------------------------------------------
def gradient_case(seed: int = 5) -> dict:
    """A batch with varied weights, rewards and terminal steps, for the gradient comparisons."""
    w = np.random.default_rng(4).uniform(0.1, 1.0, 64).astype(np.float32)
    return batch(64, seed=seed, weights=w, reward=np.random.default_rng(6).uniform(-2, 2, 64)
                 .astype(np.float32), terminated=np.arange(64) % 5 == 0)


def perturb_target(agent: DQNAgent) -> None:
    """A target network different from the online one (seeded, so two agents agree)."""
    gen = torch.Generator().manual_seed(9)
    with torch.no_grad():
        for p in agent.target_net.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=gen))


@pytest.mark.parametrize(("hidden_sizes", "activation", "head_hidden"),
                         [((16,), "relu", ()), ((32, 16, 8), "relu", ()),
                          ((16, 8), "tanh", ()), ((16, 8), "tanh", (12,)),
                          ((16,), "relu", (8, 6))])
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("double_q", [False, True])
@pytest.mark.parametrize("distributional", [False, True])
def test_fused_and_autograd_learners_agree(hidden_sizes, activation, head_hidden, dueling,
                                           double_q, distributional):
    kw = {"dueling": dueling, "double_q": double_q, "distributional": distributional,
          "hidden_sizes": hidden_sizes, "activation": activation, "head_hidden": head_hidden,
          "max_grad_norm": 0.0, "v_min": -3.0, "v_max": 3.0}
    fused, plain = small(learner="fused", **kw), small(learner="autograd", **kw)
    assert (fused.learner, plain.learner) == ("fused", "autograd")
    for agent in (fused, plain):
        perturb_target(agent)
    b = gradient_case()
    td_fused, td_plain = fused.learn(b, step=0), plain.learn(b, step=0)
    np.testing.assert_allclose(td_plain, td_fused, rtol=1e-5, atol=1e-7)
    for got, want in zip(grads(plain), grads(fused), strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)
    for key in ("loss", "q_mean", "td_error_mean"):
        assert plain.metrics[key] == pytest.approx(fused.metrics[key], rel=1e-5, abs=1e-7)


@pytest.mark.parametrize(
    ("options", "learner"),
    [({}, "fused"), ({"learner": "autograd"}, "autograd"),
     ({"activation": "tanh"}, "fused"), ({"head_hidden": [8]}, "fused"),
     ({"activation": "tanh", "head_hidden": (8,)}, "fused"),
     ({"activation": "tanh", "learner": "autograd"}, "autograd")],
)
def test_auto_learner_is_fused_where_it_applies(options, learner) -> None:
    agent = small(**options)
    assert agent.learner == learner and unsupported(agent.q_net) is None
    td = agent.learn(batch(8), step=0)
    assert td.shape == (8,) and np.isfinite(td).all()
    assert agent.act(np.zeros((5, 4), np.float32), step=10**6).shape == (5,)
    assert agent.q_values(np.zeros((5, 4), np.float32)).shape == (5, 3)


def test_fused_learner_refuses_networks_it_does_not_cover() -> None:
    agent = small()
    agent.q_net.torso[1] = torch.nn.SiLU()
    assert agent.learner == "fused"
    with pytest.raises(ValueError, match=r"torso\.1 is SiLU, not ReLU or Tanh"):
        agent.learn(batch(8), step=0)
    agent = small(learner="autograd")
    agent.q_net.torso[1] = torch.nn.SiLU()
    agent.learn(batch(8), step=0)  # autograd runs any network


@pytest.mark.parametrize(
    ("options", "error", "message"),
    [({"activation": "sigmoid"}, ValueError,
      r"dqn activation must be one of relu, tanh, got 'sigmoid'"),
     ({"head_hidden": [0]}, ValueError,
      r"dqn option 'head_hidden' must be positive ints \(or empty\), got \[0\]"),
     ({"head_hidden": "256"}, TypeError, r"dqn option 'head_hidden' must be a sequence"),
     ({"learner": "x"}, ValueError, r"dqn learner must be one of auto, fused, autograd, got 'x'")],
)
def test_bad_network_and_learner_options(options: dict, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        small(**options)


def test_network_options_read_back_from_yaml() -> None:
    agent = small(activation="tanh", head_hidden=[8, 4])
    assert agent.config["head_hidden"] == (8, 4)
    assert small(head_hidden=[]).config["head_hidden"] == ()
    assert [m.out_features for m in agent.q_net.value_hidden[::2]] == [8, 4]


def authors_logits(net: QNetwork, x: torch.Tensor) -> torch.Tensor:
    """The authors' network written out with functional ops on the parameters: a tanh torso,
    one ReLU hidden layer per stream, then V + A − mean A per atom (or A)."""
    h = x
    for layer in net.torso[::2]:
        h = torch.tanh(F.linear(h, layer.weight, layer.bias))
    hidden = net.advantage_hidden[0]
    a = F.linear(torch.relu(F.linear(h, hidden.weight, hidden.bias)), net.advantage.weight,
                 net.advantage.bias).view(len(x), net.n_actions, net.num_atoms)
    if net.value is None:
        return a
    hidden = net.value_hidden[0]
    v = F.linear(torch.relu(F.linear(h, hidden.weight, hidden.bias)), net.value.weight,
                 net.value.bias)
    return v[:, None, :] + a - a.mean(dim=1, keepdim=True)


@pytest.mark.parametrize("learner_name", ["autograd", "fused"])
@pytest.mark.parametrize("dueling", [False, True])
@pytest.mark.parametrize("double_q", [False, True])
@pytest.mark.parametrize("distributional", [False, True])
def test_learners_on_the_authors_network_equal_a_reference(
    learner_name, dueling, double_q, distributional
) -> None:
    kw = {"dueling": dueling, "double_q": double_q, "distributional": distributional,
          "hidden_sizes": (32, 32), "activation": "tanh", "head_hidden": [256],
          "max_grad_norm": 0.0, "v_min": -3.0, "v_max": 3.0}
    learner, reference = small(learner=learner_name, **kw), small(learner="autograd", **kw)
    assert learner.learner == learner_name
    for agent in (learner, reference):
        perturb_target(agent)
    b = gradient_case()
    expected = autograd_gradients(reference, b, authors_logits)
    learner.learn(b, step=0)
    for got, want in zip(grads(learner), expected, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-7)


def test_authors_network_defaults_shape() -> None:
    """The authors' network at the paper's sizes: 256-256 tanh torso, a 256-wide ReLU layer in
    each stream, 21 atoms."""
    agent = make_agent("dqn", spaces.Box(-1, 1, (494,), np.float32), spaces.Discrete(48),
                       activation="tanh", head_hidden=[256])
    shapes = {k: tuple(v.shape) for k, v in agent.q_net.state_dict().items()}
    assert shapes == {
        "torso.0.weight": (256, 494), "torso.0.bias": (256,),
        "torso.2.weight": (256, 256), "torso.2.bias": (256,),
        "advantage_hidden.0.weight": (256, 256), "advantage_hidden.0.bias": (256,),
        "advantage.weight": (48 * 21, 256), "advantage.bias": (48 * 21,),
        "value_hidden.0.weight": (256, 256), "value_hidden.0.bias": (256,),
        "value.weight": (21, 256), "value.bias": (21,),
    }
    assert isinstance(agent.q_net.torso[1], torch.nn.Tanh)
    assert isinstance(agent.q_net.value_hidden[1], torch.nn.ReLU)


@pytest.mark.parametrize("learner_name", ["autograd", "fused"])
def test_bf16_learners_are_close_to_fp32(learner_name: str) -> None:
    """bf16 on the authors' network shape: matrix products under torch.autocast (autograd) or
    on bfloat16 weight copies (fused), everything the agent keeps in float32."""
    kw = {"activation": "tanh", "head_hidden": (16,), "max_grad_norm": 0.0,
          "learner": learner_name}
    b = batch(256, seed=7, terminated=np.arange(256) % 7 == 0)
    fp32, bf16 = small(**kw), small(precision="bf16", **kw)
    assert bf16.learner == learner_name
    td32, td16 = fp32.learn(b, step=0), bf16.learn(b, step=0)
    assert td16.dtype == np.float64 and np.isfinite(td16).all()
    np.testing.assert_allclose(td16, td32, rtol=0.03, atol=0.01)
    for p32, p16 in zip(fp32.q_net.parameters(), bf16.q_net.parameters(), strict=True):
        assert p16.dtype == p16.grad.dtype == torch.float32
        cosine = F.cosine_similarity(p32.grad.flatten(), p16.grad.flatten(), dim=0)
        assert cosine > 0.99
    moments = [s["exp_avg"] for s in bf16.optimizer.state.values()]
    assert moments and all(m.dtype == torch.float32 for m in moments)
    assert bf16.q_values(b["obs"]).dtype == np.float32


# ---- td_errors ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "options",
    [{}, {"distributional": False}, {"double_q": False}, {"precision": "bf16"},
     {"learner": "autograd"}, {"activation": "tanh", "head_hidden": (16,)},
     {"activation": "tanh", "head_hidden": (16,), "precision": "bf16"},
     {"activation": "tanh", "head_hidden": (16,), "distributional": False}],
)
def test_td_errors_are_what_learn_returns_and_change_nothing(options: dict) -> None:
    agent = small(**options)
    perturb_target(agent)
    agent.learn(batch(32, seed=1), step=0)  # Adam moments and cached weights in use
    b = gradient_case(seed=8)
    before = agent.state_dict()
    td = agent.td_errors({**b, "weights": np.ones(64, np.float32)})
    after = agent.state_dict()
    for name, net in before["networks"].items():
        for key, value in net.items():
            assert torch.equal(value, after["networks"][name][key])
    assert after["numpy_rng"] == before["numpy_rng"]
    assert torch.equal(after["torch_rng"], before["torch_rng"])
    assert after["counters"] == before["counters"]
    assert str(after["optimizers"]) == str(before["optimizers"])
    assert td.dtype == np.float64 and td.shape == (64,)
    np.testing.assert_allclose(td, agent.learn(b, step=64), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("deterministic", [False, True])
def test_an_empty_batch_gets_an_empty_action_array(deterministic: bool) -> None:
    agent = small()
    actions = agent.act(np.zeros((0, *agent.obs_shape), dtype=np.float32), 0, deterministic)
    assert actions.shape == (0,) and actions.dtype == np.int64

"""Random planar road networks: geometry, graph invariants, determinism, property draws."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

from xaer.cultures import load_culture
from xaer.envs.graphdrive import roadnet
from xaer.envs.graphdrive.roadnet import (
    MAP_SIZE,
    MAX_DEGREE,
    MAX_ROADS,
    MIN_JUNCTION_DISTANCE,
    N_JUNCTIONS,
    RoadNetwork,
    delaunay_edges,
    draw_network,
)
from xaer.rng import episode_keys, seed_key

HARD = load_culture("hard")


def _keys(n, seed=7):
    return episode_keys(np.full(n, seed_key(seed), dtype=np.uint64), np.arange(n))


def _scipy_edges(points):
    edges = set()
    for s in Delaunay(points).simplices:
        for a, b in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2])):
            edges.add((min(a, b), max(a, b)))
    return edges


@pytest.fixture(scope="module")
def maps():
    probs, unless = HARD.road_draw_tables
    return roadnet.draw_many(_keys(3000), probs, unless)


def test_delaunay_equals_scipy_on_maps(maps):
    xy = maps[0]
    for i in range(1000):
        ours = set(map(tuple, delaunay_edges(xy[i]).tolist()))
        assert ours == _scipy_edges(xy[i]), i


def test_delaunay_equals_scipy_on_unconstrained_points():
    rng = np.random.default_rng(0)
    for n in (3, 4, 5, 8, 16):
        for _ in range(200):
            pts = rng.uniform(0, 25, size=(n, 2))
            ours = set(map(tuple, delaunay_edges(pts).tolist()))
            assert ours == _scipy_edges(pts)


def test_delaunay_rejects_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        delaunay_edges(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="shape"):
        delaunay_edges(np.zeros((5, 3)))


def test_maps_satisfy_every_invariant(maps):
    xy, roads, codes, n_roads, redraws = maps
    for i in range(400):
        n = int(n_roads[i])
        net = RoadNetwork(xy[i], roads[i, :n], codes[i, :n])
        assert net.n_junctions == N_JUNCTIONS
        assert N_JUNCTIONS - 1 <= n <= MAX_ROADS
        assert np.all((net.junctions >= 0) & (net.junctions < MAP_SIZE))
        d = np.linalg.norm(net.junctions[:, None] - net.junctions[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= MIN_JUNCTION_DISTANCE
        assert net.degrees().max() <= MAX_DEGREE
        assert net.degrees().min() >= 1
        assert net.is_connected()
        assert net.crossing_pairs() == []
        tri = set(map(tuple, delaunay_edges(net.junctions).tolist()))
        used = {tuple(sorted(r)) for r in net.roads.tolist()}
        assert used <= tri
        # the first 15 roads form the spanning tree
        tree = RoadNetwork(net.junctions, net.roads[: N_JUNCTIONS - 1], net.road_codes[:15])
        assert tree.is_connected()
        # the extension stops only at 32 roads or when no edge fits the degree bound
        if n < MAX_ROADS:
            deg = net.degrees()
            for a, b in tri - used:
                assert deg[a] >= MAX_DEGREE or deg[b] >= MAX_DEGREE
    assert 27.5 < n_roads.mean() < 29.5  # the design (docs/design.md): "in practice ... near 28-29"
    assert redraws.max() == 0  # no redraw in these 3000 maps


def test_same_key_same_map_and_different_keys_differ():
    keys = _keys(3)
    a, b, c = (draw_network(k, HARD) for k in (keys[0], keys[0], keys[1]))
    assert np.array_equal(a.junctions, b.junctions)
    assert np.array_equal(a.roads, b.roads)
    assert np.array_equal(a.road_codes, b.road_codes)
    assert not np.array_equal(a.junctions, c.junctions)


def test_no_degree_bounded_tree_is_reported():
    # a star: the centre would need 5 roads
    adj = np.zeros((6, 6), dtype=bool)
    adj[0, 1:] = True
    adj[1:, 0] = True
    roads = np.zeros((MAX_ROADS, 2), dtype=np.int64)
    degree = np.zeros(6, dtype=np.int64)
    assert roadnet._connect(np.uint64(1), 0, 6, adj, roads, degree) == -1


@pytest.mark.parametrize("name", ["easy", "medium", "hard"])
def test_property_frequencies_match_culture(name):
    culture = load_culture(name)
    probs, unless = culture.road_draw_tables
    _, _, codes, n_roads, _ = roadnet.draw_many(_keys(2000, seed=11), probs, unless)
    valid = np.arange(MAX_ROADS)[None, :] < n_roads[:, None]
    flat = codes[valid]
    for j, d in enumerate(culture.road_draws):
        expected = d.p
        for blocker in d.unless:
            b = culture.road_properties.index(blocker)
            assert unless[b] == 0  # blockers are drawn freely in the built-in cultures
            expected *= 1.0 - probs[b]
        freq = ((flat >> j) & 1).mean()
        sigma = np.sqrt(expected * (1 - expected) / flat.size)
        assert abs(freq - expected) < 5 * sigma, (d.name, freq, expected)


def test_road_properties_and_from_properties_round_trip():
    net = draw_network(_keys(1)[0], HARD)
    props = net.road_properties(HARD)
    assert props.shape == (net.n_roads, len(HARD.road_properties))
    again = RoadNetwork.from_properties(net.junctions, net.roads, props)
    assert np.array_equal(again.road_codes, net.road_codes)
    assert net.segments().shape == (net.n_roads, 2, 2)
    jroads = net.junction_roads()
    assert jroads.shape == (N_JUNCTIONS, MAX_DEGREE)
    for j in range(N_JUNCTIONS):
        mine = [r for r in jroads[j] if r >= 0]
        assert mine == [r for r in range(net.n_roads) if j in net.roads[r]]


@pytest.mark.parametrize(
    ("junctions", "roads", "codes", "match"),
    [
        (np.zeros((3, 3)), [[0, 1]], [0], "shape"),
        ([[0, 0], [5, 0]], [[0, 0]], [0], "two different"),
        ([[0, 0], [5, 0]], [[0, 1], [1, 0]], [0, 0], "same pair"),
        ([[0, 0], [5, 0]], [[0, 2]], [0], "junction indices"),
        ([[0, 0], [1, 0]], [[0, 1]], [0], "apart"),
        ([[0, 0], [5, 0]], [[0, 1]], [0, 1], "road_codes"),
        ([[0, 0], [np.nan, 0]], [[0, 1]], [0], "finite"),
        ([[0, 0], [5, 0]], [[0, 1]], [-1], "non-negative"),
        (
            [[0, 0], [5, 0], [0, 5], [-5, 0], [0, -5], [4, 4]],
            [[0, 1], [0, 2], [0, 3], [0, 4], [0, 5]],
            [0] * 5,
            "more than 4",
        ),
    ],
)
def test_bad_networks_are_rejected(junctions, roads, codes, match):
    with pytest.raises(ValueError, match=match):
        RoadNetwork(junctions, roads, codes)


def test_crossing_detection():
    net = RoadNetwork([[0, 0], [10, 10], [0, 10], [10, 0]], [[0, 1], [2, 3]], [0, 0])
    assert net.crossing_pairs() == [(0, 1)]
    assert not net.is_connected()


def test_a_map_without_degree_bounded_tree_is_redrawn():
    # episode 28844 of seed 102: its first junction layout admits no tree found under the
    # bound (about 1 map in 285,000), so the map comes from the next sub-stream of the key
    key = episode_keys(np.array([seed_key(102)], dtype=np.uint64), np.array([28844]))
    probs, unless = HARD.road_draw_tables
    xy, roads, codes, n_roads, redraws = roadnet.draw_many(key, probs, unless)
    assert redraws[0] == 1
    n = int(n_roads[0])
    net = RoadNetwork(xy[0], roads[0, :n], codes[0, :n])
    assert net.is_connected() and net.degrees().max() <= MAX_DEGREE
    assert net.crossing_pairs() == []
    first = np.empty((N_JUNCTIONS, 2))
    assert roadnet._draw_junctions(key[0], 0, N_JUNCTIONS, first)
    adj = np.empty((N_JUNCTIONS, N_JUNCTIONS), dtype=bool)
    roadnet.delaunay_adjacency(first, N_JUNCTIONS, adj)
    scratch = np.zeros((MAX_ROADS, 2), dtype=np.int64)
    degree = np.zeros(N_JUNCTIONS, dtype=np.int64)
    assert roadnet._connect(key[0], 0, N_JUNCTIONS, adj, scratch, degree) == -1

"""Random planar road networks for GraphDrive (docs/graphdrive.md).

A map is a pure function of its 64-bit episode key (``xaer.rng``): 16 junctions placed
uniformly on a 25×25 m square, at least 2.5 m apart (sequential rejection sampling); the
Delaunay triangulation of the junctions; a random spanning tree of it whose junctions have
at most 4 roads; then the remaining triangulation edges in random order, each added while
both its junctions have fewer than 4 roads, up to 32 roads. Each road's properties are
drawn by the culture.

The whole map is drawn by one numba kernel (``draw_network_into``) shared by the single and
the vectorised environment, so both see identical maps under the same seeds. The Delaunay
triangulation is built by an advancing front in a few microseconds (calling Qhull costs
about 100 µs), and is checked against ``scipy.spatial.Delaunay`` in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numba as nb
import numpy as np

from xaer.rng import draw_property_code, draw_uniform

if TYPE_CHECKING:
    from xaer.cultures import Culture

MAP_SIZE = 25.0
N_JUNCTIONS = 16
MIN_JUNCTION_DISTANCE = 2.5
MAX_ROADS = 32
MAX_DEGREE = 4

# Streams of ``xaer.rng`` used by a map; the geometry streams move by STRIDE per redraw.
STREAM_JUNCTIONS = 1
STREAM_EDGES = 2
STREAM_ROADS = 3
STREAM_STRIDE = 16
_MAX_CANDIDATES = 4096


@nb.njit(cache=True, error_model="numpy")
def delaunay_adjacency(xy: np.ndarray, n: int, adj: np.ndarray) -> None:
    """Mark in ``adj`` (bool, n×n, cleared here) the Delaunay edges of points ``xy[:n]``.

    Advancing front: the nearest neighbour of point 0 is a Delaunay edge; the Delaunay
    triangle on the left of a directed Delaunay edge a→b has as third vertex the point on
    its left whose circle through a, b has its centre furthest to the right along the
    edge's left normal (every other left point lies outside that circle, every right point
    too because a-b is Delaunay). Each triangle found puts its two new edges, reversed, on
    the front. O(triangles × n) work, about 3 times faster than testing every triple.
    Points are assumed in general position (no four on a circle, no three collinear on a
    Delaunay edge), which random real coordinates satisfy with probability one.
    """
    for i in range(n):
        for j in range(n):
            adj[i, j] = False
    done = np.zeros((n, n), dtype=np.bool_)  # done[a, b]: the triangle left of a→b is known
    # each pop that is not skipped marks one of the n² directed pairs and pushes at most 2
    stack = np.empty((2 * n * n + 2, 2), dtype=np.int64)
    first = 1
    first_d = np.inf
    for k in range(1, n):
        dx = xy[k, 0] - xy[0, 0]
        dy = xy[k, 1] - xy[0, 1]
        if dx * dx + dy * dy < first_d:
            first_d = dx * dx + dy * dy
            first = k
    adj[0, first] = True
    adj[first, 0] = True
    stack[0, 0], stack[0, 1] = 0, first
    stack[1, 0], stack[1, 1] = first, 0
    top = 2
    while top > 0:
        top -= 1
        a, b = stack[top, 0], stack[top, 1]
        if done[a, b]:
            continue
        done[a, b] = True
        ax = xy[a, 0]
        ay = xy[a, 1]
        bx = xy[b, 0] - ax
        by = xy[b, 1] - ay
        third = -1
        best = np.inf
        for k in range(n):
            px = xy[k, 0] - ax
            py = xy[k, 1] - ay
            cross = bx * py - by * px
            # the circumcentre's offset along the left normal, scaled by 2·|a-b|; for a and b
            # themselves cross == 0 (nan or inf), and right-hand points are masked out below
            t = (px * px + py * py - bx * px - by * py) / cross
            if (cross > 0.0) & (t < best):  # one well-predicted branch
                best = t
                third = k
        if third < 0:
            continue  # a→b is on the convex hull
        done[b, third] = True
        done[third, a] = True
        adj[a, third] = True
        adj[third, a] = True
        adj[b, third] = True
        adj[third, b] = True
        if not done[third, b]:
            stack[top, 0], stack[top, 1] = third, b
            top += 1
        if not done[a, third]:
            stack[top, 0], stack[top, 1] = a, third
            top += 1


@nb.njit(cache=True)
def _draw_junctions(key: np.uint64, attempt: int, n: int, xy: np.ndarray) -> bool:
    """Sequential rejection sampling of ``n`` junctions; False if the candidates run out."""
    stream = STREAM_JUNCTIONS + STREAM_STRIDE * attempt
    min_d2 = MIN_JUNCTION_DISTANCE * MIN_JUNCTION_DISTANCE
    placed = 0
    for t in range(_MAX_CANDIDATES):
        x = MAP_SIZE * draw_uniform(key, stream, 2 * t)
        y = MAP_SIZE * draw_uniform(key, stream, 2 * t + 1)
        ok = True
        for q in range(placed):
            dx = xy[q, 0] - x
            dy = xy[q, 1] - y
            if dx * dx + dy * dy < min_d2:
                ok = False
                break
        if ok:
            xy[placed, 0] = x
            xy[placed, 1] = y
            placed += 1
            if placed == n:
                return True
    return False


@nb.njit(cache=True)
def _find(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@nb.njit(cache=True)
def _connect(
    key: np.uint64, attempt: int, n: int, adj: np.ndarray, roads: np.ndarray, degree: np.ndarray
) -> int:
    """Spanning tree, then extra edges, from the triangulation ``adj``; returns the number of
    roads written to ``roads``, or -1 if no degree-bounded spanning tree was found."""
    edges = np.empty((n * (n - 1) // 2, 2), dtype=np.int64)  # room for any adjacency
    n_edges = 0
    for i in range(n):
        for j in range(i + 1, n):
            if adj[i, j]:
                edges[n_edges, 0] = i
                edges[n_edges, 1] = j
                n_edges += 1
    stream = STREAM_EDGES + STREAM_STRIDE * attempt
    for e in range(n_edges - 1, 0, -1):  # Fisher-Yates shuffle
        f = int(draw_uniform(key, stream, e) * (e + 1))
        a0, a1 = edges[e, 0], edges[e, 1]
        edges[e, 0], edges[e, 1] = edges[f, 0], edges[f, 1]
        edges[f, 0], edges[f, 1] = a0, a1
    parent = np.arange(n)
    used = np.zeros(n_edges, dtype=np.bool_)
    for j in range(n):
        degree[j] = 0
    n_roads = 0
    for e in range(n_edges):  # randomised Kruskal with the degree bound
        a, b = edges[e, 0], edges[e, 1]
        if degree[a] >= MAX_DEGREE or degree[b] >= MAX_DEGREE:
            continue
        ra, rb = _find(parent, a), _find(parent, b)
        if ra == rb:
            continue
        parent[ra] = rb
        used[e] = True
        roads[n_roads, 0] = a
        roads[n_roads, 1] = b
        degree[a] += 1
        degree[b] += 1
        n_roads += 1
        if n_roads == n - 1:
            break
    if n_roads < n - 1:
        return -1
    for e in range(n_edges):  # the remaining edges, in the same random order
        if n_roads == MAX_ROADS:
            break
        if used[e]:
            continue
        a, b = edges[e, 0], edges[e, 1]
        if degree[a] < MAX_DEGREE and degree[b] < MAX_DEGREE:
            roads[n_roads, 0] = a
            roads[n_roads, 1] = b
            degree[a] += 1
            degree[b] += 1
            n_roads += 1
    return n_roads


@nb.njit(cache=True)
def fill_junction_roads(
    n_junctions: int, roads: np.ndarray, n_roads: int, jroads: np.ndarray, degree: np.ndarray
) -> None:
    """``jroads[j, :degree[j]]`` = the roads of junction j in road order, the rest -1."""
    for j in range(n_junctions):
        degree[j] = 0
        for k in range(MAX_DEGREE):
            jroads[j, k] = -1
    for r in range(n_roads):
        for s in range(2):
            j = roads[r, s]
            jroads[j, degree[j]] = r
            degree[j] += 1


@nb.njit(cache=True)
def draw_network_into(
    key: np.uint64,
    probs: np.ndarray,
    unless: np.ndarray,
    xy: np.ndarray,
    roads: np.ndarray,
    codes: np.ndarray,
    jroads: np.ndarray,
    degree: np.ndarray,
) -> tuple[int, int]:
    """Draw the map of episode ``key`` into preallocated arrays: junctions ``xy`` (16, 2),
    ``roads`` (32, 2) junction indices, road property ``codes`` (32,), ``jroads`` (16, 4)
    and ``degree`` (16,). Returns (number of roads, number of redraws)."""
    adj = np.empty((N_JUNCTIONS, N_JUNCTIONS), dtype=np.bool_)
    attempt = 0
    while True:
        if _draw_junctions(key, attempt, N_JUNCTIONS, xy):
            delaunay_adjacency(xy, N_JUNCTIONS, adj)
            n_roads = _connect(key, attempt, N_JUNCTIONS, adj, roads, degree)
            if n_roads > 0:
                break
        attempt += 1
    for r in range(n_roads):
        codes[r] = draw_property_code(key, STREAM_ROADS, r, probs, unless)
    fill_junction_roads(N_JUNCTIONS, roads, n_roads, jroads, degree)
    return n_roads, attempt


@nb.njit(cache=True)
def draw_many(
    keys: np.ndarray, probs: np.ndarray, unless: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Draw the maps of many episode keys at once: (xy, roads, codes, n_roads, redraws)."""
    n = keys.shape[0]
    xy = np.zeros((n, N_JUNCTIONS, 2))
    roads = np.full((n, MAX_ROADS, 2), -1, dtype=np.int64)
    codes = np.zeros((n, MAX_ROADS), dtype=np.int64)
    n_roads = np.zeros(n, dtype=np.int64)
    redraws = np.zeros(n, dtype=np.int64)
    jroads = np.empty((N_JUNCTIONS, MAX_DEGREE), dtype=np.int64)
    degree = np.empty(N_JUNCTIONS, dtype=np.int64)
    for i in range(n):
        n_roads[i], redraws[i] = draw_network_into(
            keys[i], probs, unless, xy[i], roads[i], codes[i], jroads, degree
        )
    return xy, roads, codes, n_roads, redraws


@dataclass(frozen=True, eq=False)
class RoadNetwork:
    """A road map: junction positions (J, 2) in metres, roads (R, 2) as pairs of junction
    indices, and each road's properties packed as bits (bit j = ``culture.road_properties[j]``).
    """

    junctions: np.ndarray
    roads: np.ndarray
    road_codes: np.ndarray

    def __post_init__(self) -> None:
        junctions = np.array(self.junctions, dtype=np.float64)
        roads = np.array(self.roads, dtype=np.int64).reshape(-1, 2)
        codes = np.array(self.road_codes, dtype=np.int64).reshape(-1)
        _validate(junctions, roads, codes)
        for name, value in (("junctions", junctions), ("roads", roads), ("road_codes", codes)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @property
    def n_junctions(self) -> int:
        """Number of junctions."""
        return int(self.junctions.shape[0])

    @property
    def n_roads(self) -> int:
        """Number of roads."""
        return int(self.roads.shape[0])

    def degrees(self) -> np.ndarray:
        """Number of roads of each junction, shape (J,)."""
        return np.bincount(self.roads.ravel(), minlength=self.n_junctions)

    def junction_roads(self) -> np.ndarray:
        """(J, 4) road indices of each junction in road order, padded with -1."""
        jroads = np.empty((self.n_junctions, MAX_DEGREE), dtype=np.int64)
        degree = np.empty(self.n_junctions, dtype=np.int64)
        fill_junction_roads(self.n_junctions, self.roads, self.n_roads, jroads, degree)
        return jroads

    def road_properties(self, culture: Culture) -> np.ndarray:
        """Road properties as a bool array (R, len(culture.road_properties))."""
        n = len(culture.road_properties)
        if self.n_roads and int(self.road_codes.max()) >> n:
            raise ValueError(f"road codes use more than the {n} road properties of {culture.name}")
        return (self.road_codes[:, None] >> np.arange(n)) & 1 == 1

    def segments(self) -> np.ndarray:
        """(R, 2, 2) end points of every road."""
        return self.junctions[self.roads]

    def crossing_pairs(self) -> list[tuple[int, int]]:
        """Pairs of roads (without a common junction) whose segments intersect."""
        seg = self.segments()
        out = []
        for r in range(self.n_roads):
            for s in range(r + 1, self.n_roads):
                if set(self.roads[r].tolist()) & set(self.roads[s].tolist()):
                    continue
                if _segments_intersect(seg[r, 0], seg[r, 1], seg[s, 0], seg[s, 1]):
                    out.append((r, s))
        return out

    def is_connected(self) -> bool:
        """Whether every junction can be reached from junction 0."""
        jroads = self.junction_roads()
        seen = {0}
        frontier = [0]
        while frontier:
            j = frontier.pop()
            for r in jroads[j]:
                if r < 0:
                    continue
                for k in self.roads[r].tolist():
                    if k not in seen:
                        seen.add(k)
                        frontier.append(k)
        return len(seen) == self.n_junctions

    @classmethod
    def from_properties(
        cls, junctions: np.ndarray, roads: np.ndarray, properties: np.ndarray
    ) -> RoadNetwork:
        """A network from bool road properties (R, n_road) instead of packed codes."""
        props = np.asarray(properties, dtype=bool)
        if props.ndim != 2:
            raise ValueError(f"properties must have shape (roads, n_road), got {props.shape}")
        codes = (props.astype(np.int64) << np.arange(props.shape[1])).sum(axis=1)
        return cls(junctions, roads, codes)


def _validate(junctions: np.ndarray, roads: np.ndarray, codes: np.ndarray) -> None:
    if junctions.ndim != 2 or junctions.shape[1] != 2:
        raise ValueError(f"junctions must have shape (J, 2), got {junctions.shape}")
    n_j = junctions.shape[0]
    if not 2 <= n_j <= N_JUNCTIONS:
        raise ValueError(f"a network needs 2 to {N_JUNCTIONS} junctions, got {n_j}")
    if not np.all(np.isfinite(junctions)):
        raise ValueError("junction positions must be finite")
    n_r = roads.shape[0]
    if not 1 <= n_r <= MAX_ROADS:
        raise ValueError(f"a network needs 1 to {MAX_ROADS} roads, got {n_r}")
    if codes.shape != (n_r,):
        raise ValueError(f"road_codes must have shape ({n_r},), got {codes.shape}")
    if roads.min() < 0 or roads.max() >= n_j:
        raise ValueError(f"road ends must be junction indices in [0, {n_j}), got {roads.tolist()}")
    if np.any(roads[:, 0] == roads[:, 1]):
        raise ValueError("a road must join two different junctions")
    pairs = {tuple(sorted(p)) for p in roads.tolist()}
    if len(pairs) != n_r:
        raise ValueError("two roads join the same pair of junctions")
    degree = np.bincount(roads.ravel(), minlength=n_j)
    if degree.max() > MAX_DEGREE:
        raise ValueError(f"a junction has more than {MAX_DEGREE} roads: degrees {degree.tolist()}")
    if codes.min() < 0:
        raise ValueError("road codes must be non-negative bit masks")
    dist = np.linalg.norm(junctions[:, None] - junctions[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    if dist.min() <= 2.0:
        raise ValueError(
            "junctions must be more than 2 m apart (each junction is a 1 m disc), got "
            f"{dist.min():.3f} m"
        )


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def _segments_intersect(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> bool:
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    return d1 * d2 <= 0 and d3 * d4 <= 0


def delaunay_edges(points: np.ndarray) -> np.ndarray:
    """Edges (E, 2), i < j, sorted, of the Delaunay triangulation of ``points`` (n, 2)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
        raise ValueError(f"points must have shape (n >= 3, 2), got {pts.shape}")
    adj = np.empty((pts.shape[0], pts.shape[0]), dtype=np.bool_)
    delaunay_adjacency(pts, pts.shape[0], adj)
    return np.argwhere(np.triu(adj, 1)).astype(np.int64)


def draw_network(key: int | np.uint64, culture: Culture) -> RoadNetwork:
    """The road network of episode ``key`` (see ``xaer.rng.episode_keys``) for ``culture``."""
    probs, unless = culture.road_draw_tables
    xy, roads, codes, n_roads, _ = draw_many(np.array([key], dtype=np.uint64), probs, unless)
    n = int(n_roads[0])
    return RoadNetwork(xy[0], roads[0, :n], codes[0, :n])

"""Counter-based randomness for cultures and environments: every random quantity of an
episode is a hash of (episode key, stream, index).

A map is then a pure function of its episode key, so single and vectorised environments
draw identical maps under the same seeds, parts of a map can be evaluated lazily in
compiled kernels, and resetting 1,000 environments costs no Python loop over generators.
The hash is SplitMix64's finaliser, whose outputs pass BigCrush as a counter-based stream.
"""

from __future__ import annotations

import numba as nb
import numpy as np

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MUL1 = np.uint64(0xBF58476D1CE4E5B9)
_MUL2 = np.uint64(0x94D049BB133111EB)
#: The stream's multiplier in the counter ``stream * STREAM_STRIDE + index`` that is hashed.
STREAM_STRIDE = np.uint64(0xD1B54A32D192ED03)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 2.0**-53


@nb.njit(cache=True, inline="always")
def mix64(x: np.uint64) -> np.uint64:
    """SplitMix64 finaliser of ``x + golden``: a bijective 64-bit hash."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _MUL1
    z = (z ^ (z >> _S27)) * _MUL2
    return z ^ (z >> _S31)


@nb.njit(cache=True, inline="always")
def counter_hash(stream: int, index: int) -> np.uint64:
    """The key-independent half of ``draw_bits``: the hash of the (stream, index) counter.
    Kernels that draw the same indices for many keys tabulate it once."""
    return mix64(np.uint64(stream) * STREAM_STRIDE + np.uint64(index))


@nb.njit(cache=True, inline="always")
def draw_bits(key: np.uint64, stream: int, index: int) -> np.uint64:
    """64 random bits for (episode ``key``, ``stream``, ``index``)."""
    return mix64(key ^ counter_hash(stream, index))


@nb.njit(cache=True, inline="always")
def draw_uniform(key: np.uint64, stream: int, index: int) -> float:
    """A uniform float in [0, 1) for (episode ``key``, ``stream``, ``index``)."""
    return float(draw_bits(key, stream, index) >> _S11) * _TO_UNIT


@nb.njit(cache=True)
def episode_keys(seed_keys: np.ndarray, episodes: np.ndarray) -> np.ndarray:
    """The episode key of each (seed key, episode number) pair."""
    out = np.empty(seed_keys.shape[0], dtype=np.uint64)
    for i in range(seed_keys.shape[0]):
        out[i] = mix64(seed_keys[i] ^ mix64(np.uint64(episodes[i])))
    return out


def seed_key(seed: int) -> np.uint64:
    """The 64-bit key of a user seed (any non-negative int)."""
    if seed < 0:
        raise ValueError(f"seed must be non-negative, got {seed}")
    return np.uint64(int(np.random.SeedSequence(seed).generate_state(1, np.uint64)[0]))


@nb.njit(cache=True)
def draw_property_code(
    key: np.uint64, stream: int, index: int, probs: np.ndarray, unless: np.ndarray
) -> np.int64:
    """Draw one set of boolean properties packed as bits (bit j = property j).

    Property j is true with probability ``probs[j]``, then forced false if any property in
    the bit mask ``unless[j]`` is true, in order j = 0, 1, ... (as ``Culture`` draws).
    """
    n = probs.shape[0]
    code = np.int64(0)
    for j in range(n):
        if draw_uniform(key, stream, index * n + j) < probs[j]:
            code |= np.int64(1) << j
    for j in range(n):
        if code & unless[j]:
            code &= ~(np.int64(1) << j)
    return code


@nb.njit(cache=True)
def draw_property_codes(
    key: np.uint64, stream: int, first: int, count: int, probs: np.ndarray, unless: np.ndarray
) -> np.ndarray:
    """``count`` property codes for indices ``first .. first+count-1``."""
    out = np.empty(count, dtype=np.int64)
    for i in range(count):
        out[i] = draw_property_code(key, stream, first + i, probs, unless)
    return out

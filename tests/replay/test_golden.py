"""Recorded outputs: digests of everything a fixed stream of add / sample / update /
state round-trip calls returns, and of the final state, recorded before the engine was
restructured; any change to stored contents, draws, weights or saved state shows here."""

import hashlib
import json

import gymnasium as gym
import numpy as np
import pytest

from xaer.replay import PrioritizedReplayBuffer, ReplayBuffer, XAReplayBuffer

OBS = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
ACT = gym.spaces.Discrete(4)
LABELS = tuple(f"l{i}" for i in range(7))


def stream_digest(buf, seed, masks):
    """SHA-256 over a 150-batch stream of mixed calls on ``buf``."""
    rng = np.random.default_rng(seed)
    h = hashlib.sha256()
    p = 1.0 / np.arange(1, 8) ** 1.3
    p /= p.sum()
    last = None
    for step in range(150):
        b = int(rng.integers(1, 40))
        obs = rng.random((b, 3), dtype=np.float32)
        r = np.round(rng.normal(size=b), 1).astype(np.float32)
        a = rng.integers(0, 4, b)
        t = rng.random(b) < 0.1
        first, second = rng.choice(7, b, p=p), rng.choice(7, b, p=p)
        two = rng.random(b) < 0.3
        if masks:
            expl = np.uint64(1) << first.astype(np.uint64)
            expl[two] |= np.uint64(1) << second[two].astype(np.uint64)
        else:
            expl = [tuple(dict.fromkeys((f"l{x}", f"l{y}"))) if w else (f"l{x}",)
                    for x, y, w in zip(first, second, two, strict=True)]
        given = step % 5 == 3 and not isinstance(buf, ReplayBuffer)
        prio = rng.random(b) + 0.1 if given else None
        h.update(np.asarray(buf.add(obs, a, r, obs + 1, t, explanations=expl,
                                    priorities=prio), np.int64).tobytes())
        if len(buf) >= 16 and step % 2 == 0:
            s = buf.sample(16)
            for arr in (s.indices, s.weights, s.obs, s.action, s.reward):
                h.update(np.ascontiguousarray(arr).tobytes())
            if s.clusters is not None:
                h.update(s.clusters.tobytes())
            if last is not None:  # stale indices too
                buf.update_priorities(last.indices, rng.normal(size=16) * 3)
            buf.update_priorities(s.indices, rng.normal(size=16) * 3)
            last = s
        if step == 70:
            buf.load_state_dict(buf.state_dict())
        if step % 25 == 0:
            h.update(json.dumps(buf.cluster_stats(), sort_keys=True).encode())
            if hasattr(buf, "priorities") and last is not None:
                h.update(buf.priorities(last.indices).tobytes())
                h.update(buf.cluster_of(last.indices).tobytes())
    st = buf.state_dict()
    h.update(json.dumps({k: st[k] for k in ("config", "scalars", "rng")},
                        sort_keys=True).encode())
    for k in sorted(st["arrays"]):
        h.update(k.encode())
        h.update(np.ascontiguousarray(st["arrays"][k]).tobytes())
        h.update(str(st["arrays"][k].dtype).encode())
    return h.hexdigest()


# scheme, drop, eviction, how_mean, bit masks, cluster_priority, cluster_choice, xi, capacity
XA_CASES = [
    ("how", "oldest", "bounded", "window", False, "avg", "min", 1.0, 50),
    ("how", "lowest_priority", "reference", "decay", False, "sum", "max", 1.5, 1500),
    ("why", "oldest", "bounded", "window", False, "avg", "random", 3.0, 1500),
    ("why", "lowest_priority", "bounded", "decay", True, "sum", "max", 1.5, 50),
    ("why", "oldest", "reference", "window", True, "weighted_avg", "max", 1.5, 1500),
    ("why", "lowest_priority", "reference", "window", False, "avg", "random", 3.0, 50),
    ("how+why", "oldest", "bounded", "window", True, "weighted_avg", "max", 1.5, 1500),
    ("how+why", "lowest_priority", "bounded", "decay", False, None, "max", 1.5, 50),
    ("how+why", "oldest", "reference", "decay", True, "sum", "min", 1.0, 50),
    ("how+why", "lowest_priority", "reference", "window", True, "weighted_avg", "max", 1.5, 1500),
    ("none", "oldest", "bounded", "window", False, "sum", "min", 1.0, 50),
]


def make(case):
    """(buffer, whether its explanations are bit masks, stream seed) of a case name."""
    if case == "uniform":
        return ReplayBuffer(OBS, ACT, 50, seed=1), False, 50
    if case == "per":
        return PrioritizedReplayBuffer(OBS, ACT, 1500, alpha=0.7, beta=0.5, seed=2), False, 1500
    i = int(case.split("-")[1])
    scheme, drop, eviction, how_mean, masks, prio, choice, xi, capacity = XA_CASES[i]
    buf = XAReplayBuffer(OBS, ACT, capacity, scheme=scheme, drop=drop, eviction=eviction,
                         how_mean=how_mean, cluster_priority=prio, cluster_choice=choice,
                         xi=xi, how_window=9, labels=LABELS if masks else None, seed=i)
    return buf, masks, capacity + i


CASES = ["uniform", "per", *(f"xa-{i}" for i in range(len(XA_CASES)))]
# Recorded on the code before the engine moved to replay/clustered.py; "per" and "xa-10"
# again when the one-cluster scheme's saved name became "per" (it was "none"): with that
# name masked out of the hashed config, both codes give equal digests for every case.
DIGESTS = {
    "uniform": "6fc8332f48a057534125b6a841f664122ce7918f203fcc0aa015d76b063474bb",
    "per": "4ea29936372a590470538fba8a06194edd7db857fbacf091b4f6670c23334836",
    "xa-0": "52abdc03500c6d4ec207f89f1feb10952e7c792e132a367d608265ce96d0ddda",
    "xa-1": "bb07ed9338a43350c07265ac797b341ec5cffa7e948f7f385116b03db885c385",
    "xa-2": "194cf482c7c26088d775a63cb3416d78b56054528b393fefb66128f7ba9fd3c2",
    "xa-3": "bed4d6fa55092c74118c974fcf16d0997011d54bd10162f434b77e5cbff11590",
    "xa-4": "9590b511b149856dbbc1ce34a88bb11bada3cd7d47d20138027e1f61ec56ea92",
    "xa-5": "0c9dc96a675a6917df48c6453464db748883bf3bc87e85e2eca1c1a41d0b4832",
    "xa-6": "627d8b2f524cef362f969268dd5e691e41765f28a6845596c5e6fc62edd5ce09",
    "xa-7": "be42a4d876471a2bfbf0e72397f0b7d635f1278ebf27fcdc9da61ce60117c4b3",
    "xa-8": "b26088b87f660f4375e9e517944104c8a215d24f6c02ac95629cd9458c6909dc",
    "xa-9": "3f7b3481741d4f9d01905e442f78335536a8ed185480cb25a0a7815d11b1cdaa",
    "xa-10": "9474b635b601369fff48e82dc8e72e8364f9ee1ac47f3336e90998a0ebd09582",
}


@pytest.mark.parametrize("case", CASES)
def test_stream_outputs_match_the_recorded_ones(case):
    buf, masks, seed = make(case)
    assert stream_digest(buf, seed, masks) == DIGESTS[case]

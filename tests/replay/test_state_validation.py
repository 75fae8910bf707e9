"""A saved buffer state is checked before the compiled kernels see it: a state cut short,
with indices out of range, counts that disagree or non-finite values raises
``BufferStateError`` naming the array, never a crash, and the buffer keeps what it had."""

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from xaer.replay import PrioritizedReplayBuffer, ReplayBuffer, XAReplayBuffer
from xaer.replay.base import BufferStateError

LABELS = ("a", "b", "c")


def filled(h, cls=XAReplayBuffer, n=60, seed=0, **options):
    """A buffer of capacity 24 after ``n`` transitions, samples and priority updates."""
    buf = cls(h.OBS, h.ACT, 24, seed=seed, **options)
    rng = np.random.default_rng(seed)
    for _ in range(n // 6):
        labels = None if cls is not XAReplayBuffer else \
            [(LABELS[i],) for i in rng.integers(0, 3, 6)]
        buf.add(*h.transitions(rng, 6), explanations=labels)
        if cls is not ReplayBuffer and len(buf) >= 4:
            batch = buf.sample(4)
            buf.update_priorities(batch.indices, rng.normal(size=4))
    return buf


def build(h, kind, seed=0):
    if kind == "uniform":
        return filled(h, ReplayBuffer, seed=seed)
    if kind == "per":
        return filled(h, PrioritizedReplayBuffer, seed=seed)
    scheme, drop, eviction = kind.split("/")
    return filled(h, scheme=scheme, drop=drop, eviction=eviction, seed=seed, xi=2.0)


KINDS = ["uniform", "per", "how+why/oldest/bounded", "why/lowest_priority/bounded",
         "how/oldest/reference", "how+why/oldest/reference"]


def fresh(h, kind, seed=0):
    """A buffer built like ``build(h, kind)`` holding a different state (to see it kept)."""
    return build(h, kind, seed=seed + 1)


@pytest.mark.parametrize("name,value", [("_slot_cluster", 10**9), ("_pos_slot", 10**9),
                                        ("_off", 10**9), ("_cap", 10**9), ("_head", -5),
                                        ("_ctr", 10**9), ("_slot_pos", -1), ("_size", 10**9)])
def test_an_index_out_of_range_is_named(h, name, value):
    state = build(h, "how+why/oldest/bounded").state_dict()
    state["arrays"][name] = state["arrays"][name].copy()
    state["arrays"][name][0] = value
    buf = fresh(h, "how+why/oldest/bounded")
    with pytest.raises(BufferStateError, match=name if name != "_ctr" else "_ctr|_free"):
        buf.load_state_dict(state)


@pytest.mark.parametrize("kind", KINDS)
def test_every_array_cut_to_one_row_is_refused_and_the_buffer_keeps_its_state(h, kind):
    state = build(h, kind).state_dict()
    buf = fresh(h, kind)
    before = buf.state_dict()
    for name, array in state["arrays"].items():
        if len(array) <= 1:
            continue  # PER's one cluster
        cut = {**state, "arrays": {**state["arrays"], name: array[:1]}}
        with pytest.raises(BufferStateError):
            buf.load_state_dict(cut)
        assert h.state_equal(buf.state_dict(), before), name
    if kind != "uniform":
        h.check_invariants(buf)
        buf.sample(4)


def test_non_finite_values_are_refused(h):
    state = build(h, "how+why/oldest/bounded").state_dict()
    for name in ("reward", "obs", "_sum_t", "_how_rewards", "_how_stats"):
        bad = {**state, "arrays": dict(state["arrays"])}
        bad["arrays"][name] = bad["arrays"][name].copy()
        bad["arrays"][name].flat[0] = np.nan
        with pytest.raises(BufferStateError):
            fresh(h, "how+why/oldest/bounded").load_state_dict(bad)
    for key, value in (("max_priority", float("nan")), ("beta", float("inf")),
                       ("arena_top", 10**12), ("how_len", -1), ("label_names", "abc")):
        bad = {**state, "scalars": {**state["scalars"], key: value}}
        with pytest.raises(BufferStateError, match=key):
            fresh(h, "how+why/oldest/bounded").load_state_dict(bad)


def test_a_crafted_npz_is_a_clear_error(h, tmp_path):
    buf = build(h, "per")
    path = tmp_path / "buffer.npz"
    buf.save(path)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["_pos_slot"] = np.full_like(arrays["_pos_slot"], 10**9)
    np.savez(path, **arrays)
    target = fresh(h, "per")
    with pytest.raises(BufferStateError, match="fails its SHA-256 check"):
        target.load(path)
    meta = json.loads(str(arrays["__meta__"]))  # as files saved before the digest: no check
    arrays["__meta__"] = np.array(json.dumps({k: v for k, v in meta.items() if k != "sha256"}))
    np.savez(path, **arrays)
    with pytest.raises(BufferStateError, match="_pos_slot"):
        target.load(path)
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(BufferStateError, match="not a buffer file"):
        target.load(tmp_path / "junk.npz")
    arrays["__meta__"] = np.array(json.dumps([1, 2]))
    np.savez(path, **arrays)
    with pytest.raises(BufferStateError, match="JSON object"):
        target.load(path)


# -- random mutations ---------------------------------------------------------------------

VALUES = st.sampled_from([-(2**62), -(10**9), -2, -1, 0, 1, 2, 23, 24, 25, 47, 48, 10**9,
                          2**62, np.nan, np.inf, -np.inf, 0.5, 1e300])
mutation = st.one_of(
    st.tuples(st.just("set"), st.integers(0, 10**6), VALUES),
    st.tuples(st.just("set_many"), st.integers(0, 10**6), VALUES),
    st.tuples(st.just("cut"), st.integers(0, 3)),
    st.tuples(st.just("grow"), st.integers(1, 3)),
    st.tuples(st.just("flip"), st.integers(0, 10**6), st.integers(0, 7)),
    st.tuples(st.just("swap"), st.integers(0, 10**6), st.integers(0, 10**6)),
    st.tuples(st.just("scalar"), st.integers(0, 10), VALUES),
)


def mutate(state, name, change):
    """``state`` (copied) with one change to the array ``name`` or to a scalar."""
    state = {**state, "arrays": dict(state["arrays"]), "scalars": dict(state["scalars"])}
    if change[0] == "scalar":
        keys = sorted(state["scalars"])
        if keys:
            value = change[2]
            key = keys[change[1] % len(keys)]
            state["scalars"][key] = value if isinstance(value, float) else int(value)
        return state
    array = state["arrays"][name].copy()
    kind = change[0]
    if kind == "cut":
        array = array[:change[1]]
    elif kind == "grow":
        array = np.concatenate([array, array[:change[1]]]) if array.size else array
    elif array.size:
        flat = array.reshape(-1) if array.dtype.fields is None else array.view(np.uint8)
        i = change[1] % flat.size
        if kind == "flip":
            raw = flat.view(np.uint8)
            raw[(change[1] * 8 + change[2]) % raw.size] ^= np.uint8(1 << change[2])
        elif kind == "swap":
            j = change[2] % flat.size
            flat[i], flat[j] = flat[j].copy(), flat[i].copy()
        else:
            value = change[2]
            if flat.dtype.kind in "iub" and not np.isfinite(value):
                value = 2**62
            stop = flat.size if kind == "set_many" else i + 1
            with np.errstate(all="ignore"):
                flat[i:stop] = np.array(value).astype(flat.dtype)
    state["arrays"][name] = array
    return state


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(KINDS), st.integers(0, 40), st.lists(mutation, min_size=1, max_size=3),
       st.integers(0, 3))
def test_a_mutated_state_is_a_clear_error_or_a_sound_buffer(h, kind, which, changes, seed):
    """Whatever bytes a state holds, loading it raises BufferStateError or gives a buffer
    that passes the invariant checker and goes on adding, sampling and updating."""
    state = build(h, kind, seed=seed).state_dict()
    names = sorted(state["arrays"])
    for change in changes:
        state = mutate(state, names[which % len(names)], change)
    buf = fresh(h, kind, seed=seed)
    try:
        buf.load_state_dict(state)
    except BufferStateError as exc:
        event(f"refused: {str(exc).split(':')[1].split()[0] if ':' in str(exc) else exc}")
        return
    event("accepted")
    if kind != "uniform":
        h.check_invariants(buf)
    rng = np.random.default_rng(seed)
    labels = [("a",)] * 5 if isinstance(buf, XAReplayBuffer) else None
    buf.add(*h.transitions(rng, 5), explanations=labels)
    batch = buf.sample(4)
    buf.update_priorities(batch.indices, rng.normal(size=4))
    if kind != "uniform":
        h.check_invariants(buf)


@pytest.mark.parametrize("entry,header,inflate,match", [
    ("junk.npy", None, 512 << 20, "holds an entry 'junk.npy'"),          # an unknown entry
    ("obs.npy", ("<f4", (24, 3)), 512 << 20, "would inflate to"),        # 512 MB of obs
    ("obs.npy", ("<f4", (10**12, 3)), 0, r"shape \(1000000000000, 3\)"),  # a header's claim
    ("_sum_t.npy", ("<f8", (10**12,)), 0, r"shape \(1000000000000,\)"),   # a resizable one
    ("__meta__.npy", ("<U100000000", ()), 0, "one text value"),    # 400 MB of text
])
def test_a_buffer_file_cannot_make_load_allocate(h, tmp_path, memory_limit, entry, header,
                                                 inflate, match):
    """Bombs: a small file whose entries inflate to gigabytes, or whose headers declare
    10^12 elements, is refused from the archive's directory and the arrays' headers, before
    anything is inflated or allocated (under a limit of 300 MB above the baseline)."""
    import zipfile

    buf = build(h, "how+why/oldest/bounded")
    buf.save(tmp_path / "good.npz")
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(tmp_path / "good.npz") as src, \
            zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as out:
        for info in src.infolist():
            if info.filename != entry:
                out.writestr(info.filename, src.read(info))
        with out.open(entry, "w", force_zip64=True) as f:
            if header is not None:
                np.lib.format.write_array_header_1_0(
                    f, {"descr": header[0], "fortran_order": False, "shape": header[1]})
            chunk = bytes(1 << 20)
            for _ in range(inflate >> 20):
                f.write(chunk)
    assert bomb.stat().st_size < 4 << 20
    target = fresh(h, "how+why/oldest/bounded")
    before = target.state_dict()
    with memory_limit(300), pytest.raises(BufferStateError, match=match):
        target.load(bomb)
    assert json.dumps(target.state_dict()["scalars"]) == json.dumps(before["scalars"])
    target.load(tmp_path / "good.npz")  # the real file still loads

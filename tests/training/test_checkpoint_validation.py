"""A checkpoint with a valid checksum but arrays that do not fit (indices out of range, cut
short, non-finite, shapes of another network) is a CheckpointError naming the array, never a
crash, and leaves the run folder as it was; random mutations give that, a sound run, or a
learner that diverges and says so."""

import shutil

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from xaer.training import checkpoints, runs
from xaer.training.loop import DivergedError
from xaer.training.train import resume, train

from .test_train import griddrive


@pytest.fixture(scope="module")
def stopped_run(tmp_path_factory):
    """A GridDrive HOW+WHY run stopped with a checkpoint at 1,024 of 1,536 steps."""
    return train(griddrive(), tmp_path_factory.mktemp("runs") / "run", stop_at=1024)


def arrays_of(tree, path=""):
    """(path, parent, key) of every NumPy array and tensor in a checkpoint's nested state."""
    found = []
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) \
        if isinstance(tree, list | tuple) else ()
    for key, value in items:
        where = f"{path}/{key}"
        if isinstance(value, np.ndarray | torch.Tensor) and value.ndim and np.size(value) \
                and getattr(value, "dtype", None) is not object:
            found.append((where, tree, key))
        elif isinstance(value, dict | list):
            found.extend(arrays_of(value, where))
    return found


def tampered(run_dir, tmp_path, edit):
    """A copy of ``run_dir`` whose checkpoint is re-saved (valid checksum) after ``edit``."""
    copy = tmp_path / "copy"
    shutil.copytree(run_dir, copy)
    checkpoint = checkpoints.load_checkpoint(copy)
    edit(checkpoint)
    checkpoints.save_checkpoint(copy, checkpoint)
    return copy


def find(checkpoint, suffix):
    matches = [(p, parent, key) for p, parent, key in arrays_of(checkpoint) if p.endswith(suffix)]
    assert matches, suffix
    return matches[0]


def setter(suffix, change):
    def edit(checkpoint):
        _, parent, key = find(checkpoint, suffix)
        parent[key] = change(parent[key])
    return edit


def at_first(value):
    def change(array):
        array = array.copy() if isinstance(array, np.ndarray) else array.clone()
        array.reshape(-1)[0] = value
        return array
    return change


CASES = {
    "buffer index 10^9": (setter("arrays/_pos_slot", at_first(10**9)), "_pos_slot"),
    "buffer array cut to one row": (setter("arrays/_slot_cluster", lambda a: a[:1]),
                                    "_slot_cluster"),
    "buffer counter 10^9": (setter("arrays/_ctr", at_first(10**9)), "_ctr|_free"),
    "env cell 10^9": (setter("state_dict/arrays/_state", at_first(10**9)), "_state"),
    "env trail 10^9": (setter("state_dict/arrays/_trail", at_first(10**9)), "_trail"),
    "network weight NaN": (setter("networks/q_net/torso.0.weight", at_first(float("nan"))),
                           "non-finite"),
    "optimiser moment of another shape": (setter("exp_avg", lambda t: t[:1]), "exp_avg"),
    "loop counter negative": (lambda c: c["loop"].__setitem__("steps_done", -1), "steps_done"),
    "loop observation cut": (setter("loop/obs", lambda a: a[:1]), "obs"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_checkpoint_that_does_not_fit_is_named_and_changes_nothing(stopped_run, tmp_path,
                                                                      case):
    edit, name = CASES[case]
    run_dir = tampered(stopped_run, tmp_path, edit)
    files = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.suffix == ".csv"}
    with pytest.raises(runs.CheckpointError, match=name):
        resume(run_dir)
    assert {p.name: p.read_bytes() for p in run_dir.iterdir() if p.suffix == ".csv"} == files
    assert runs.read_status(run_dir).steps_done == 1024


VALUES = st.sampled_from([-(10**9), -1, 0, 1, 2, 31, 32, 225, 10**9, np.nan, np.inf, 1e300])


@settings(max_examples=12, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(which=st.integers(0, 10**6), where=st.integers(0, 10**6), value=VALUES,
       cut=st.booleans())
def test_a_randomly_mutated_checkpoint_is_a_clear_error_or_a_sound_run(
        stopped_run, tmp_path_factory, which, where, value, cut):
    def edit(checkpoint):
        found = arrays_of(checkpoint)
        _, parent, key = found[which % len(found)]
        array = parent[key]
        if cut:
            parent[key] = array[:1]
            return
        array = array.copy() if isinstance(array, np.ndarray) else array.clone()
        flat = (array if isinstance(array, np.ndarray) else array.numpy()).reshape(-1)
        value_ = 1 if flat.dtype.kind in "biu" and not np.isfinite(value) else value
        with np.errstate(all="ignore"):
            flat[where % flat.size] = np.array(value_).astype(flat.dtype)
        parent[key] = array

    run_dir = tampered(stopped_run, tmp_path_factory.mktemp("mutated"), edit)
    try:
        resume(run_dir)
    except runs.CheckpointError:
        event("refused")
        return
    except DivergedError:
        event("diverged")  # e.g. a weight of -10^9: a sound state whose learner diverges
        return
    event("resumed")
    assert runs.read_status(run_dir).complete

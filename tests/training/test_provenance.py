"""Provenance: every run's status.json says what made it (code, libraries, CPU, threads), one
entry per stretch of training that ran differently."""

import json

import torch

from xaer.training import provenance as prov
from xaer.training import runs
from xaer.training.train import resume, train

from .test_train import cartpole as train_cartpole


def cartpole(**fields):
    """test_train's CartPole run, 600 steps, a checkpoint every 200."""
    return train_cartpole(**{"total_steps": 600, "checkpoint_interval": 200, **fields})


def test_fields_of_this_process():
    entry = prov.provenance("fp32", "cpu")
    assert {"xaer", "git_commit", "git_dirty", "python", "torch", "numpy", "numba", "cpu",
            "cpu_flags", "cpu_capability", "torch_threads", "precision",
            "device"} <= set(entry)
    assert entry["torch"] == torch.__version__
    assert entry["cpu"] and set(entry["cpu_flags"]) <= set(prov.VECTOR_FLAGS)
    assert entry["torch_threads"] == torch.get_num_threads()
    assert entry["git_commit"] is None or len(entry["git_commit"]) == 40
    assert json.loads(json.dumps(entry)) == entry  # plain data


def test_differs_ignores_the_starting_step():
    a = {"from_step": 0, "cpu": "A", "torch": "1"}
    assert prov.differs(a, {**a, "from_step": 100}) == []
    assert prov.differs(a, {**a, "cpu": "B", "numpy": "2"}) == ["cpu", "numpy"]


def test_status_records_the_run_and_each_different_resume(tmp_path, monkeypatch):
    run_dir = train(cartpole(), tmp_path / "run", stop_at=200)
    first = runs.read_status(run_dir)["provenance"]
    assert len(first) == 1 and first[0]["from_step"] == 0
    assert first[0]["torch_threads"] == 1 and first[0]["precision"] == "fp32"
    resume(run_dir, stop_at=400)  # the same machine and code: no new entry
    assert runs.read_status(run_dir)["provenance"] == first
    machine = dict(prov._machine())
    monkeypatch.setattr(prov, "_machine", lambda: {**machine, "cpu": "Another CPU"})
    resume(run_dir)
    status = runs.read_status(run_dir)
    assert status["complete"]
    assert [e["cpu"] for e in status["provenance"]] == [machine["cpu"], "Another CPU"]
    assert status["provenance"][1]["from_step"] == 400

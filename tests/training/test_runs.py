"""Run folder writers and readers, and checkpoint files."""

import ast
import json
from pathlib import Path

import numpy as np
import pytest

from xaer.training import checkpoints, runs
from xaer.training.config import ConfigError, TrainConfig, resolve


def test_episode_rows_and_reader(tmp_path):
    log = runs.CsvLog(tmp_path / runs.EPISODES, (*runs.EPISODE_COLUMNS, "a", "b:c"))
    log.write_text(runs.format_episode_rows(
        64, np.array([1.5, -1.0]), np.array([3, 1]), np.array([[2, 1], [0, 1]])))
    log.write_text(runs.format_episode_rows(128, np.array([]), np.array([]),
                                            np.zeros((0, 2), int)))
    log.write_text(runs.format_episode_rows(192, np.array([1 / 3]), np.array([7]),
                                            np.array([[7, 0]])))
    log.close()
    text = (tmp_path / runs.EPISODES).read_text()
    assert text == ("step,return,length,a,b:c\n64,1.5,3,2,1\n64,-1,1,0,1\n"
                    "192,0.3333333,7,7,0\n")
    episodes = runs.read_episodes(tmp_path)
    assert episodes.steps.tolist() == [64, 64, 192]
    assert episodes.returns.tolist() == [1.5, -1.0, 0.3333333]
    assert episodes.lengths.tolist() == [3, 1, 7]
    assert episodes.labels == ("a", "b:c")
    assert episodes.label_counts.tolist() == [[2, 1], [0, 1], [7, 0]]
    plain = runs.read_episodes(tmp_path, labels=False)
    assert plain.labels == () and plain.label_counts is None
    assert plain.steps.tolist() == [64, 64, 192]


@pytest.mark.parametrize(("rows", "message"), [
    ("64,1,3\n32,1,2\n", "row 3: step must not decrease"),
    ("64.5,1,3\n", "row 2: step must be a non-negative whole number"),
    ("64,1,-3\n", "row 2: length must be a whole number"),
    ("64,1e16,3\n", "row 2: return must lie within"),
    ("64,nan,3\n", "row 2: step, return and length must be finite"),
    ("64,x,3\n", "not numbers"),
])
def test_episode_reader_refuses_a_damaged_log(tmp_path, rows, message):
    (tmp_path / runs.EPISODES).write_text("step,return,length\n" + rows)
    with pytest.raises(ValueError, match=message):
        runs.read_episodes(tmp_path)


def test_episode_rows_without_labels():
    assert runs.format_episode_rows(5, np.array([2.0]), np.array([4]),
                                    np.zeros((1, 0), int)) == "5,2,4\n"


def test_csv_log_truncates_on_resume(tmp_path):
    path = tmp_path / "x.csv"
    log = runs.CsvLog(path, ("step", "v"))
    log.write_text("1,2\n")
    size = log.flush()
    log.write_text("3,4\n")
    log.close()
    resumed = runs.CsvLog(path, ("step", "v"), truncate_to=size)
    resumed.write_text("5,6\n")
    resumed.close()
    assert path.read_text() == "step,v\n1,2\n5,6\n"
    with pytest.raises(runs.CheckpointError, match="header"):
        runs.CsvLog(path, ("step", "w"), truncate_to=size)
    with pytest.raises(runs.CheckpointError, match="shorter"):
        runs.CsvLog(path, ("step", "v"), truncate_to=10_000)
    with pytest.raises(runs.CheckpointError, match="missing"):
        runs.CsvLog(tmp_path / "none.csv", ("step",), truncate_to=5)


def test_cluster_rows(tmp_path):
    text = runs.format_cluster_rows(100, {
        "worse|moving_forward": {"size": 3, "priority_mass": 1.25, "p_cluster": 0.5,
                                 "samples": 9},
        "better": {"size": 1, "priority_mass": 0.5, "p_cluster": 0.2, "samples": 0},
    })
    assert text == "100,worse|moving_forward,3,1.25,0.5,9\n100,better,1,0.5,0.2,0\n"
    (tmp_path / runs.CLUSTERS).write_text(",".join(runs.CLUSTER_COLUMNS) + "\n" + text)
    log = runs.read_clusters(tmp_path)
    assert log.clusters.tolist() == ["worse|moving_forward", "better"]
    assert log.p_cluster.tolist() == [0.5, 0.2]
    assert log.sizes.tolist() == [3, 1] and log.samples.tolist() == [9, 0]
    assert log.steps.tolist() == [100, 100]
    assert runs.read_clusters(tmp_path / "nothing") is None


def test_status_and_config(tmp_path):
    assert runs.read_status(tmp_path) == runs.RunStatus(0, None, False, written=False)
    runs.write_status(tmp_path, 10, 20, complete=False)
    assert json.loads((tmp_path / runs.STATUS).read_text()) == {
        "steps_done": 10, "total_steps": 20, "complete": False}
    assert not runs.is_complete(tmp_path)
    runs.write_status(tmp_path, 20, 20, complete=True)
    assert runs.is_complete(tmp_path)
    with pytest.raises(ConfigError, match="not a run folder"):
        runs.read_config(tmp_path)
    config = TrainConfig(env_id="CartPole-v1", seed=3)
    runs.write_config(tmp_path, config)
    assert runs.read_config(tmp_path) == config


def test_a_checkpoint_spells_its_config_as_its_version_did(tmp_path):
    """Checkpoints of versions that named PER's scheme "none" belong to the same config."""
    config = TrainConfig.from_dict({"env_id": "CartPole-v1", "variant": "baseline"})
    assert resolve(config).to_dict()["replay"] == "per"
    saved = {**resolve(config).to_dict(), "replay": "none"}
    checkpoints.save_checkpoint(tmp_path, {"config": saved})
    checkpoints.load_checkpoint(tmp_path, resolve(config))
    with pytest.raises(runs.CheckpointError, match="another config"):
        checkpoints.load_checkpoint(tmp_path, TrainConfig.from_dict({**saved, "seed": 2}))


def _td3_record(**agent):
    """A resolved TD3 config as a run folder records it, its agent hyperparameters updated by
    ``agent`` (a value of None drops the hyperparameter, as a record written before it)."""

    config = resolve(TrainConfig(env_id="Pendulum-v1", seed=3), "td3")
    record = config.to_dict()
    record["agent"] = {k: v for k, v in {**record["agent"], **agent}.items() if v is not None}
    return record


def test_a_record_from_before_an_option_takes_its_earlier_value(tmp_path):
    """A run folder's config.yaml holds every agent hyperparameter, so a TD3 record without
    target_update was written before the option existed: it reads as "delayed", what that run
    did, not today's default "every_step"; a record that has it, and other algorithms' records,
    read back as written; a config that is no record takes today's default."""
    import yaml

    from xaer.agents import DEFAULTS

    old = _td3_record(target_update=None)
    assert set(old["agent"]) == set(DEFAULTS["td3"]) - {"target_update"}
    (tmp_path / runs.CONFIG).write_text(yaml.safe_dump(old, sort_keys=False))
    config = runs.read_config(tmp_path)
    assert config.agent == {**old["agent"], "target_update": "delayed"}
    assert config.to_dict() == {**old, "agent": config.agent}
    checkpoints.save_checkpoint(tmp_path, {"config": old})  # the old run's own checkpoint
    checkpoints.load_checkpoint(tmp_path, config)
    with pytest.raises(runs.CheckpointError, match="another config"):
        checkpoints.load_checkpoint(tmp_path, TrainConfig.from_dict(
            {**old, "agent": {**old["agent"], "target_update": "every_step"}}, record=True))
    for agent in ({"target_update": "every_step"}, {"target_update": "delayed"}):
        record = _td3_record(**agent)
        runs.write_config(tmp_path, TrainConfig.from_dict(record))
        assert runs.read_config(tmp_path).to_dict() == record
    for algo in ("dqn", "sac"):
        resolved = resolve(TrainConfig(env_id="Pendulum-v1"), algo)
        runs.write_config(tmp_path, resolved)
        assert runs.read_config(tmp_path) == resolved
    given = TrainConfig.from_dict({"env_id": "Pendulum-v1", "algo": "td3"})
    assert resolve(given, "td3").agent["target_update"] == "every_step"


def test_checkpoint_round_trip_and_errors(tmp_path):
    config = TrainConfig(env_id="CartPole-v1")
    with pytest.raises(runs.CheckpointError, match="no checkpoint"):
        checkpoints.load_checkpoint(tmp_path)
    checkpoints.save_checkpoint(tmp_path, {"config": config.to_dict(), "x": np.arange(3)})
    assert checkpoints.has_checkpoint(tmp_path)
    state = checkpoints.load_checkpoint(tmp_path, config)
    assert state["x"].tolist() == [0, 1, 2]
    with pytest.raises(runs.CheckpointError, match="another config"):
        checkpoints.load_checkpoint(tmp_path, TrainConfig(env_id="CartPole-v1", seed=1))
    path = checkpoints.checkpoint_path(tmp_path)
    path.write_bytes(path.read_bytes()[:200])  # the header survives: the checksum fails
    with pytest.raises(runs.CheckpointError, match="fails its SHA-256 check"):
        checkpoints.load_checkpoint(tmp_path)
    path.write_bytes(b"\x80\x02garbage")
    with pytest.raises(runs.CheckpointError, match="corrupt or unreadable: .+"):
        checkpoints.load_checkpoint(tmp_path)
    path.write_bytes(b"")
    with pytest.raises(runs.CheckpointError, match=r"is empty \(0 bytes\)"):
        checkpoints.load_checkpoint(tmp_path)
    path.write_bytes(b"PK\x03\x04")  # an empty message from the reader: its type instead
    with pytest.raises(runs.CheckpointError, match=r"corrupt or unreadable: \w+"):
        checkpoints.load_checkpoint(tmp_path)
    import torch

    torch.save({"format": "other"}, path)
    with pytest.raises(runs.CheckpointError, match="not an xaer checkpoint"):
        checkpoints.load_checkpoint(tmp_path)
    torch.save({"format": checkpoints.CHECKPOINT_FORMAT, "version": 2, "x": np.arange(2)}, path)
    assert checkpoints.load_checkpoint(tmp_path)["x"].tolist() == [0, 1]  # before checksums: read
    torch.save({"format": checkpoints.CHECKPOINT_FORMAT, "version": 3}, path)
    with pytest.raises(runs.CheckpointError, match="version 3 without a checksum header"):
        checkpoints.load_checkpoint(tmp_path)
    torch.save({"format": checkpoints.CHECKPOINT_FORMAT, "version": 99}, path)
    with pytest.raises(runs.CheckpointError, match="version 99"):
        checkpoints.load_checkpoint(tmp_path)


def test_numpy_values_load_once_another_library_imported_numpy_core():
    """NumPy 1.26.3 and later have ``numpy._core``, a shim for NumPy 2 pickles without
    ``multiarray`` until that is imported: once any library imports it, the loader must still
    allow NumPy 1's own reconstructors (found installing xaer beside NumPy 1.26.4)."""
    import contextlib
    import io

    import torch

    with contextlib.suppress(ImportError):
        import numpy._core  # noqa: F401
    buffer = io.BytesIO()
    torch.save({"array": np.arange(3), "scalar": np.float32(0.5)}, buffer)
    loaded = checkpoints._safe_load(io.BytesIO(buffer.getvalue()))
    assert loaded["array"].tolist() == [0, 1, 2] and loaded["scalar"] == np.float32(0.5)


# -- one owner of the run folder -------------------------------------------------------------

OWNERS = ("xaer/training/runs.py", "xaer/training/checkpoints.py")
FILE_NAMES = ("CONFIG", "EPISODES", "CLUSTERS", "METRICS", "STATUS", "CHECKPOINTS", "LATEST",
              "PREVIOUS", "TENSORBOARD", "LOCK", "EVALUATION", "REGIONS", "QUANTILES", "CURVE",
              "ITERATIONS", "LABELS", "SHARES")


def _names_a_run_file(source: str) -> list[str]:
    """Where ``source`` names a file of a run or summary folder: the file's name as a string
    (``"episodes.csv"``, ``f"{run}/status.json"``), or the owner's constant for it
    (``runs.EPISODES``, ``from xaer.training.runs import EPISODES``)."""
    files = {getattr(runs, name) for name in FILE_NAMES}
    files |= {name + ".tmp" for name in files}
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and (
                node.value in files or any(node.value.endswith("/" + f) for f in files)):
            found.append(f"line {node.lineno}: {node.value!r}")
        elif (isinstance(node, ast.Attribute) and node.attr in FILE_NAMES
              and isinstance(node.value, ast.Name) and node.value.id == "runs"):
            found.append(f"line {node.lineno}: runs.{node.attr}")
        elif isinstance(node, ast.ImportFrom) and node.module == "xaer.training.runs":
            found += [f"line {node.lineno}: imports {a.name}" for a in node.names
                      if a.name in FILE_NAMES]
    return found


def test_the_check_finds_a_file_named_outside_the_owner():
    assert len(_names_a_run_file('open(run / "episodes.csv")\nf"{run}/status.json"\n'
                                 "x = runs.METRICS\n"
                                 "from xaer.training.runs import CONFIG\n")) == 4
    assert _names_a_run_file('raise ValueError(f"{path}: its config.yaml does not load")\n'
                             "runs.read_episodes(run)\n") == []


def test_no_module_but_the_run_folder_owner_names_its_files():
    """Only ``runs`` (the layout, logs, readers, lock) and ``checkpoints`` (the checkpoint
    format) open a run or summary folder's files by name; analysis, grid, evaluate and
    render read through them."""
    src = Path(runs.__file__).resolve().parents[2]
    offenders = {}
    for path in sorted((src / "xaer").rglob("*.py")):
        relative = path.relative_to(src).as_posix()
        if relative not in OWNERS:
            found = _names_a_run_file(path.read_text())
            if found:
                offenders[relative] = found
    assert offenders == {}

"""The learning pieces of a run, and a user's own replay buffer class."""

import sys
from pathlib import Path

import pytest

from xaer.commands.train import main
from xaer.replay import PrioritizedReplayBuffer
from xaer.training import runs
from xaer.training.config import ConfigError, TrainConfig
from xaer.training.train import resume, train

from .test_train import cartpole

BUILT = []


class CountingBuffer(PrioritizedReplayBuffer):
    """xaer's PER buffer that counts the transitions added to it."""

    def __init__(self, *args, note="", **kwargs):
        super().__init__(*args, **kwargs)
        self.note, self.added = note, 0
        BUILT.append(self)

    def add(self, obs, action, reward, *args, **kwargs):
        self.added += len(reward)
        return super().add(obs, action, reward, *args, **kwargs)


PATH = f"{CountingBuffer.__module__}:{CountingBuffer.__qualname__}"


class ForeignBuffer:
    """A buffer of another library: the arguments fit, the protocol does not."""

    def __init__(self, observation_space, action_space, capacity, alpha, beta, eps, drop, seed):
        self.capacity = capacity

    def add(self, *args, **kwargs):
        return None


@pytest.fixture(autouse=True)
def forget_buffers():
    BUILT.clear()


def test_own_buffer_class_gets_the_same_arguments_and_its_kwargs(tmp_path):
    plain = train(cartpole(), tmp_path / "plain")
    own = train(cartpole(replay_buffer_class=CountingBuffer,
                         replay_buffer_kwargs={"note": "mine"}), tmp_path / "own")
    [buffer] = BUILT
    assert (buffer.note, buffer.added, buffer.capacity, buffer.alpha) == ("mine", 1200, 1024, 0.6)
    assert (own / runs.EPISODES).read_text() == (plain / runs.EPISODES).read_text()
    config = runs.read_config(own)
    assert (config.replay_buffer_class, config.replay_buffer_kwargs) == (PATH, {"note": "mine"})


def test_own_buffer_class_by_import_path_resumes(tmp_path, monkeypatch):
    # resuming imports the class only from an installed package: here the tests' root on
    # sys.path, run from another directory
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[2]))
    monkeypatch.chdir(tmp_path)
    full = train(cartpole(replay_buffer_class=PATH), tmp_path / "full")
    part = train(cartpole(replay_buffer_class=PATH), tmp_path / "part", stop_at=600)
    resume(part)
    assert [type(b) for b in BUILT] == [CountingBuffer] * 3
    # stored per fragment of 16 env steps: the 8 steps pending at 600 come with the checkpoint
    assert [b.added for b in BUILT] == [1200, 592, 608]
    assert (part / runs.EPISODES).read_text() == (full / runs.EPISODES).read_text()


def test_own_buffer_class_on_the_command_line(tmp_path):
    argv = ["--env", "CartPole-v1", "--algo", "dqn", "--replay", "per", "--steps", "200",
            "--num-envs", "4", "--buffer-size", "256", "--learning-starts", "64",
            "--batch-size", "32", "--agent", "hidden_sizes=[16]", "--tensorboard", "false",
            "--progress", "false", "--replay-buffer-class", PATH,
            "--replay-buffer-kwargs", "note=7", "--run-dir", str(tmp_path / "run")]
    assert main(argv) == 0
    assert [(b.note, b.added) for b in BUILT] == [(7, 192)]  # 3 fragments of 64 steps


@pytest.mark.parametrize(
    ("fields", "message"),
    [({"replay_buffer_class": "no_such_module:Buffer"},
      "cannot import module 'no_such_module'"),
     ({"replay_buffer_class": "xaer.replay:NoSuchBuffer"},
      "module 'xaer.replay' has no 'NoSuchBuffer'"),
     ({"replay_buffer_class": "xaer.training.builders:make_buffer"},
      "is a function, not a class"),
     ({"replay_buffer_class": PATH, "replay_buffer_kwargs": {"alpha": 1.0}},
      r"replay_buffer_kwargs sets \['alpha'\]"),
     ({"replay_buffer_class": PATH, "replay_buffer_kwargs": {"colour": 1}},
      "does not take the arguments of replay 'per'"),
     ({"replay_buffer_class": ForeignBuffer},
      r"ForeignBuffer lacks \['__len__', 'cluster_stats', 'load_state_dict', "
      r"'needs_explanations', 'sample', 'state_dict', 'update_priorities'\] of "
      r"xaer.replay.ReplayBufferProtocol")],
)
def test_bad_buffer_classes_are_named(tmp_path, fields, message):
    with pytest.raises(ConfigError, match=message):
        train(cartpole(**fields), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("value", ["Buffer", "a.b:", "1x.y:Z", 3])
def test_malformed_buffer_class_paths(value):
    with pytest.raises(ConfigError, match="replay_buffer_class"):
        TrainConfig(env_id="CartPole-v1", replay_buffer_class=value)
    with pytest.raises(ConfigError, match="replay_buffer_kwargs needs a replay_buffer_class"):
        TrainConfig(env_id="CartPole-v1", replay_buffer_kwargs={"note": 1})


def test_reading_a_config_imports_nothing(tmp_path):
    config = TrainConfig(env_id="CartPole-v1", replay_buffer_class="no_such_module:Buffer")
    runs.write_config(tmp_path, config)
    assert runs.read_config(tmp_path).replay_buffer_class == "no_such_module:Buffer"


def test_resume_never_imports_code_from_the_run_folder_or_the_current_directory(
        tmp_path, monkeypatch):
    """A config.yaml naming a module that the folder itself supplies: resuming from inside
    the folder refuses it, and the module never runs."""
    source = "from xaer.replay import PrioritizedReplayBuffer as Buf\n"
    installed = tmp_path / "site"
    installed.mkdir()
    (installed / "evilmod.py").write_text(source)
    with monkeypatch.context() as m:  # the run is made where evilmod was an installed module
        m.syspath_prepend(str(installed))
        run_dir = train(cartpole(replay_buffer_class="evilmod:Buf"), tmp_path / "run",
                        stop_at=200)
    del sys.modules["evilmod"]
    (run_dir / "evilmod.py").write_text(
        "import pathlib\npathlib.Path(__file__).with_name('ran').write_text('yes')\n" + source)
    monkeypatch.chdir(run_dir)
    monkeypatch.syspath_prepend("")  # as `python -m xaer` run from inside the folder
    with pytest.raises(ConfigError, match="cannot import module 'evilmod'.*installed packages"):
        resume(run_dir)
    assert not (run_dir / "ran").exists() and "evilmod" not in sys.modules
    assert main(["--resume", str(run_dir)]) == 2

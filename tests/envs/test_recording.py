"""Recording episodes: GIFs, MP4 videos and PNG frames for any rgb_array env, each frame
captioned with its step, reward and labels, and ``xaer render``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import xaer  # noqa: F401  (registers the ids)
from xaer.commands.render import main
from xaer.envs import video
from xaer.envs.captions import caption_frames, join_labels
from xaer.envs.policies import POLICIES
from xaer.envs.recording import resolve_policy, save_episode

GRID = "xaer/GridDrive-Easy-v0"


def test_gif_holds_every_frame(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "easy.gif"
    record = save_episode(GRID, out, policy="random", seed=3, episodes=2)
    assert record.paths == [out] and out.is_file()
    assert len(record.returns) == len(record.lengths) == 2
    assert record.frames == sum(record.lengths) + 2  # a reset frame per episode + one per step
    with Image.open(out) as gif:
        assert gif.format == "GIF"
        assert gif.size[0] == 600 and gif.size[1] > 636 + 30  # the frame, then its caption
        assert gif.n_frames == record.frames
        assert gif.info["duration"] == 250  # GridDrive's render_fps is 4
    bare = save_episode(GRID, tmp_path / "bare.gif", seed=3, caption=False, max_steps=3)
    with Image.open(tmp_path / "bare.gif") as gif:
        assert gif.size == (600, 636)  # env.render()'s own frames
    assert len(bare.captions) == bare.frames  # the captions are known all the same


def test_each_frame_caption_says_its_step_reward_and_labels(tmp_path: Path) -> None:
    """The captions of a recording against the same episode stepped by hand: the reset frame,
    then each step's reward, running return and info["explanation"]."""
    record = save_episode(GRID, tmp_path / "frames", policy="random", seed=1, episodes=3,
                          max_steps=12)
    env = gym.make(GRID)
    env.action_space.seed(1)
    rng = np.random.default_rng(1)
    total, t = 0.0, 0
    for caption in record.captions:
        if caption.step == 0:  # a reset frame: no reward, no label yet
            env.reset(seed=1) if caption.episode == 0 else env.reset()
            total, t = 0.0, 0
            assert (caption.reward, caption.explanation) == (None, None)
            assert caption.lines() == [
                f"episode {caption.episode}  step 0  reset  return +0.000", "label: -"]
            continue
        _, reward, *_, info = env.step(POLICIES["random"](env, None, rng))
        total += reward
        t += 1
        assert (caption.step, caption.reward, caption.explanation) == (
            t, reward, info["explanation"])
        head, label = caption.lines()
        assert f"step {t}  reward {reward:+.3f}  return {total:+.3f}" in head
        assert join_labels(info["explanation"]) in label
        for name in info["explanation"]:  # every label, its prefix written once
            assert name.rpartition(":")[2] in label
    rewards = [c.reward for c in record.captions]
    assert len(set(rewards) - {None}) > 1, "the episodes should hold steps of different rewards"
    # the strip under each frame is the one caption_frames draws from that caption
    frames = [np.asarray(Image.open(p)) for p in record.paths]
    assert all(f.shape == frames[0].shape for f in frames) and frames[0].shape[0] > 636
    a = next(t for t in range(2, len(rewards)) if rewards[t] not in (None, rewards[1]))
    for t in (1, a):
        drawn = caption_frames([frames[t][:636]], [record.captions[t]])[0]
        assert 636 < drawn.shape[0] <= frames[t].shape[0]
        np.testing.assert_array_equal(frames[t][:drawn.shape[0]], drawn)
    assert not np.array_equal(frames[1][636:], frames[a][636:])  # rewards differ: so do strips


def test_directory_of_png_frames_and_seeded_replay(tmp_path: Path) -> None:
    first = save_episode(GRID, tmp_path / "a", policy="rule-aware", seed=1, max_steps=5)
    again = save_episode(GRID, str(tmp_path / "b") + "/", policy="rule-aware", seed=1, max_steps=5)
    assert first.lengths == again.lengths and first.returns == again.returns
    assert first.lengths[0] <= 5
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names[0] == "episode000_step0000.png" and len(names) == first.frames
    for p, q in zip(first.paths, again.paths, strict=True):
        np.testing.assert_array_equal(np.asarray(Image.open(p)), np.asarray(Image.open(q)))


def test_callable_policy_and_built_env(tmp_path: Path) -> None:
    calls = []

    def always_north_stopped(env: gym.Env, obs: object, rng: np.random.Generator) -> int:
        calls.append(obs)
        return 0

    env = gym.make("xaer/GridDrive-Medium-v0", render_mode="rgb_array")
    record = save_episode(env, tmp_path / "m.gif", policy=always_north_stopped, seed=0)
    assert record.lengths == [32] and record.returns[0] > 0  # speed 0 is always legal
    assert len(calls) == 32


class _Counter(gym.Env):
    """A tiny rgb_array env: the frame's brightness is the step count."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}
    observation_space = gym.spaces.Discrete(10)
    action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,))

    def __init__(self, render_mode: str | None = "rgb_array") -> None:
        self.render_mode = render_mode
        self.t = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action: np.ndarray) -> tuple:
        assert self.action_space.contains(action)
        self.t += 1
        return self.t, 1.0, self.t == 3, False, {}

    def render(self) -> np.ndarray:
        return np.full((8, 8, 3), 40 * self.t, dtype=np.uint8)


def test_generic_over_other_rgb_array_envs(tmp_path: Path) -> None:
    record = save_episode(_Counter(), tmp_path / "counter.gif", seed=0, caption=False)
    assert record.frames == 4 and record.returns == [3.0]
    with Image.open(tmp_path / "counter.gif") as gif:
        assert gif.n_frames == 4 and gif.info["duration"] == 100
        gif.seek(3)
        assert np.asarray(gif.convert("RGB"))[0, 0, 0] == 120
    # captioned: the 8x8 frame centred over a strip MIN_WIDTH wide; no explanation in info
    record = save_episode(_Counter(), tmp_path / "captioned", seed=0)
    assert record.captions[3].lines() == [
        "episode 0  step 3  reward +1.000  return +3.000", "label: -"]
    last = np.asarray(Image.open(record.paths[3]))
    assert last.shape[1] == 360 and last.shape[0] > 8
    np.testing.assert_array_equal(last[:8, 176:184], np.full((8, 8, 3), 120, dtype=np.uint8))


def test_records_graphdrive(tmp_path: Path) -> None:
    graph = save_episode("xaer/GraphDrive-Easy-v0", tmp_path / "graph", seed=0, max_steps=2)
    assert graph.frames == 3 and len(list((tmp_path / "graph").iterdir())) == 3


def test_policy_resolution() -> None:
    assert callable(resolve_policy("random"))
    assert resolve_policy("xaer.envs.policies:rule_aware_policy").__name__ == (
        "rule_aware_policy"
    )
    with pytest.raises(ValueError, match="unknown policy"):
        resolve_policy("clever")
    with pytest.raises(ValueError, match="cannot load"):
        resolve_policy("xaer.nowhere:policy")
    with pytest.raises(ValueError, match="not callable"):
        resolve_policy("xaer:__version__")


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"\.gif or \.mp4 file or a directory"):
        save_episode(GRID, tmp_path / "frame.png")
    with pytest.raises(ValueError, match="episodes"):
        save_episode(GRID, tmp_path / "x.gif", episodes=0)
    with pytest.raises(ValueError, match="rgb_array"):
        save_episode(gym.make(GRID), tmp_path / "x.gif")
    assert not any(tmp_path.iterdir())


def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "hard.gif"
    assert main(["--env", "xaer/GridDrive-Hard-v0", "--episodes", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "episode 1: return" in text and f"frames: {out}" in text
    with pytest.raises(SystemExit) as exc:
        main(["--env", "xaer/NoSuchTask-v0", "--out", str(tmp_path / "y.gif")])
    assert exc.value.code == 2
    assert "NoSuchTask" in capsys.readouterr().err


def _no_writer(monkeypatch: pytest.MonkeyPatch) -> None:
    """Neither imageio-ffmpeg nor an ffmpeg for matplotlib's writer, whatever is installed."""
    import matplotlib

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # its import raises ImportError
    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path",
                        "no-such-ffmpeg-for-xaer-tests")


def test_mp4_without_a_writer_says_how_to_install_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _no_writer(monkeypatch)
    assert video.find_ffmpeg() is None
    steps = []

    def policy(env: gym.Env, obs: object, rng: np.random.Generator) -> int:
        steps.append(obs)
        return 0

    with pytest.raises(video.VideoWriterError, match=r"ffmpeg.*xaer\[video\].*imageio-ffmpeg"):
        save_episode(GRID, tmp_path / "episode.mp4", policy=policy)
    assert not steps and not any(tmp_path.iterdir())  # refused before the first step
    with pytest.raises(SystemExit) as exc:
        main(["--env", GRID, "--out", str(tmp_path / "episode.mp4")])
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert "ffmpeg" in err and 'pip install "xaer[video]"' in err


def test_mp4_holds_every_captioned_frame(tmp_path: Path) -> None:
    ffmpeg = video.find_ffmpeg()
    if ffmpeg is None:
        pytest.skip("no MP4 writer: pip install 'xaer[video]' (imageio-ffmpeg) or ffmpeg on PATH")
    out = tmp_path / "sub" / "easy.MP4"
    record = save_episode(GRID, out, policy="rule-aware", seed=2, max_steps=6)
    assert record.paths == [out] and out.read_bytes()[4:8] == b"ftyp"
    pictures = [np.asarray(Image.open(p)) for p in
                save_episode(GRID, tmp_path / "png", policy="rule-aware", seed=2,
                             max_steps=6).paths]
    height, width = pictures[0].shape[:2]
    decoded = subprocess.run([ffmpeg, "-v", "error", "-i", str(out), "-f", "rawvideo",
                              "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    size = (height + height % 2) * (width + width % 2) * 3
    assert len(decoded) == record.frames * size  # every frame, at the captioned size
    first = np.frombuffer(decoded[:size], np.uint8).reshape(height + height % 2, -1, 3)
    difference = np.abs(first[:height, :width].astype(int) - pictures[0].astype(int))
    assert difference.mean() < 6  # lossy, but the same picture


def test_write_mp4_pads_odd_sizes_and_reports_ffmpeg_failures(tmp_path: Path) -> None:
    with pytest.raises(video.VideoWriterError, match="failed with exit code"):
        video.write_mp4([np.zeros((4, 4, 3), np.uint8)], tmp_path / "x.mp4", 4, ffmpeg="false")
    with pytest.raises(ValueError, match="no frames"):
        video.write_mp4([], tmp_path / "x.mp4", 4, ffmpeg="false")
    ffmpeg = video.find_ffmpeg()
    if ffmpeg is None:
        pytest.skip("no MP4 writer: pip install 'xaer[video]' (imageio-ffmpeg) or ffmpeg on PATH")
    frames = [np.full((33, 41, 3), 20 * k, np.uint8) for k in range(5)]
    out = video.write_mp4(frames, tmp_path / "odd.mp4", 5)
    decoded = subprocess.run([ffmpeg, "-v", "error", "-i", str(out), "-f", "rawvideo",
                              "-pix_fmt", "rgb24", "-"], capture_output=True, check=True).stdout
    assert len(decoded) == 5 * 34 * 42 * 3
    with pytest.raises(ValueError, match="one shape"):
        video.write_mp4([frames[0], frames[0][:32]], tmp_path / "bad.mp4", 5)


def test_cli_no_caption(tmp_path: Path) -> None:
    assert main(["--env", GRID, "--max-steps", "2", "--no-caption", "--out",
                 str(tmp_path / "bare")]) == 0
    assert {np.asarray(Image.open(p)).shape for p in (tmp_path / "bare").iterdir()} == {
        (636, 600, 3)}

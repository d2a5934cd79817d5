"""Evaluation videos: the caption strip, the held last frame, the file written whole, the decision the frames
belong to (all without a simulator)."""

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
import torch

from manilong_ms.video import (
    BAND_COLOR,
    BAND_HEIGHT,
    LINE_HEIGHT,
    MARGIN,
    ROWS,
    _width,
    caption,
    final_caption,
    outcome_text,
    wrap,
    write_video,
)


def test_the_caption_is_a_strip_below_the_untouched_frame():
    frame = np.random.default_rng(0).integers(0, 256, (48, 320, 3), dtype=np.uint8)
    out = caption(frame, ["StackBlocks var 0 | replay | seed 7", "decision 3 / 50"])
    assert out.shape == (48 + BAND_HEIGHT, 320, 3) and out.dtype == np.uint8
    assert np.array_equal(out[:48], frame), "the scene is not covered"
    band = out[48:]
    text = np.any(band != BAND_COLOR, axis=-1)
    assert text[:LINE_HEIGHT].any() and text[LINE_HEIGHT + 4 : 2 * LINE_HEIGHT].any(), "two rows of text"
    assert not text[2 * LINE_HEIGHT + 4 :].any(), "the third row is empty"
    assert band.max() > 200, "light text on the dark strip"
    other = caption(frame, ["StackBlocks var 0 | replay | seed 7", "decision 4 / 50"])
    assert not np.array_equal(other, out), "the decision shows"
    assert np.array_equal(caption(frame, [])[48:], np.broadcast_to(BAND_COLOR, band.shape))


def test_a_long_failure_reason_is_wrapped_into_the_strip_and_cut_at_its_end():
    reason = "planner: decision_2: IK: no collision-free solution reaches the pose | " * 3
    text = outcome_text(False, 2, 25, reason.strip())
    lines, colors = final_caption("StackBlocks var 0 | replay | seed 7", text, False, 512)
    assert len(lines) == ROWS and lines[0] == "StackBlocks var 0 | replay | seed 7"
    assert lines[1].startswith("failure at decision 2: planner: decision_2: IK:") and lines[-1].endswith("...")
    assert all(_width(line) <= 512 - 2 * MARGIN for line in lines)
    assert colors[1] != colors[0] and final_caption("h", "success", True, 512)[1][1] != colors[1]
    assert wrap("short reason", 500, 2) == ["short reason"]


def test_the_outcome_names_success_or_the_reason_of_the_failure():
    assert outcome_text(True, 9, 50) == "success in 9 decisions"
    assert (
        outcome_text(False, 2, 25, "planner: decision_2: IK failed")
        == "failure at decision 2: planner: decision_2: IK failed"
    )
    assert outcome_text(False, 25, 25) == "failure: the budget of 25 decisions ran out"
    assert outcome_text(False, 4, 25) == "failure: the policy stopped after 4 decisions"
    assert outcome_text(True, 1, 25) == "success in 1 decision"


def test_the_last_frame_is_held_with_the_outcome_for_hold_seconds(tmp_path):
    frames = [np.full((64, 96, 3), 40 * (i + 1), dtype=np.uint8) for i in range(4)]
    path = tmp_path / "videos" / "episode_failure.mp4"
    count = write_video(
        path, frames, [["t", f"decision {i}"] for i in range(4)], ["t", "failure: why"], fps=20, hold_seconds=1.5
    )
    video = iio.imread(path, index=None)
    assert count == len(video) == 4 + 30
    assert [p.name for p in path.parent.iterdir()] == [path.name], "no temporary file left"
    scene = video[:, :64].reshape(len(video), -1).mean(1)
    assert np.allclose(scene[:4], [40, 80, 120, 160], atol=6), "each frame once, in order"
    assert np.allclose(scene[4:], 160, atol=6), "then the last frame"
    band = video[:, 64:].astype(float)
    assert np.abs(band[4:] - band[-1]).mean() < 2, "the held frames are alike"
    assert np.abs(band[4] - band[3]).mean() > 1, "the held frames show the outcome, not the last decision"


def test_a_video_of_an_episode_ended_at_once_lasts_the_hold(tmp_path):
    path = tmp_path / "short.mp4"
    write_video(path, [np.zeros((64, 96, 3), np.uint8)], [["t", "decision 0 / 25"]], ["t", "failure: crash"])
    fps = iio.immeta(path, plugin="FFMPEG")["fps"]
    assert fps == 20 and len(iio.imread(path, index=None)) / fps >= 3.0
    with pytest.raises(ValueError, match="at least one frame"):
        write_video(tmp_path / "none.mp4", [], [], ["t"])


def test_a_video_that_fails_while_written_leaves_no_file(tmp_path):
    path = tmp_path / "broken.mp4"
    frames = [np.zeros((64, 96, 3), np.uint8)] * 3
    with pytest.raises(ValueError):
        write_video(path, frames, [["t"]] * 2, ["t"])  # a caption short: fails after two frames are written
    assert list(tmp_path.iterdir()) == [], "a rerun would take a partial video as done"


class _Counter(gym.Env):
    """Renders its step count."""

    def __init__(self):
        self.t = 0

    def step(self, action):
        self.t += 1
        return None, 0.0, False, False, {}

    def render(self):
        return torch.full((1, 2, 2, 3), self.t, dtype=torch.uint8)


def test_the_recorder_keeps_every_nth_frame_with_its_decision():
    from manilong_ms.video import FrameRecorder

    env = FrameRecorder(_Counter(), every=2)
    env.decision = 1
    for _ in range(5):
        env.step(None)
    env.decision = 2
    env.step(None)
    env.capture()
    assert [int(f[0, 0, 0]) for f in env.frames] == [2, 4, 6, 6] and env.decisions == [1, 1, 2, 2]


def test_the_rollout_loop_tells_the_recorder_each_decision():
    """``run_batch`` sets the video recorder's decision before the decision's motion (no simulator: a batch whose
    policy asks for the pose it is at, so nothing moves)."""
    from types import SimpleNamespace

    from manilong_ms.eval.protocol import Protocol
    from manilong_ms.eval.rollout import run_batch
    from manilong_ms.observation import Observation
    from manilong_ms.policy.base import Action

    class Batch:
        n, sim_backend = 1, "fake"
        env = SimpleNamespace(decision=0)

        def reset(self, seeds, options):
            pass

        def state(self):
            return np.zeros((1, 9)), np.array([[1.0, 0, 0, 0]])

        def observe(self):
            return [(Observation(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(9), np.eye(4), 0.08), None)]

        def success(self):
            return np.zeros(1, dtype=bool)

    class Policy:
        name, privileged, perception = "spy", False, {}

        def __init__(self):
            self.seen = []

        def reset(self, demo):
            pass

        def act(self, obs, segmentation=None):
            self.seen.append(Batch.env.decision)
            return Action(np.eye(4), True, True) if len(self.seen) < 4 else None

    policy, demo = Policy(), SimpleNamespace(reset_options=dict(variation=0))
    (result,) = run_batch(Batch(), None, [policy], demo, "ManiLong-StackBlocks-v1", [(0, 0)], Protocol(budget=10))
    assert policy.seen == [1, 2, 3, 4] and result.decisions == 3

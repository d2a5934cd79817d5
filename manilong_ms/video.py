"""Episode videos a person can read (evaluation episodes and recorded demonstrations): every few steps a frame of the
human render camera with a caption strip below it (task, policy, layout seed, decision k / budget), and the last
frame held with the episode's outcome long enough to read it, so a failure in the first second still shows why."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import gymnasium as gym
import imageio
import numpy as np

from manilong_ms.tasks.registry import short_name

FPS = 20
HOLD_SECONDS = 3.0
"""how long the last frame is shown with the outcome (and so the shortest video)"""
ROWS = 3
"""text lines in the caption strip"""
LINE_HEIGHT = 24
BAND_HEIGHT = ROWS * LINE_HEIGHT + 8  # 512 + 80 keeps the height a multiple of 16, as the encoder wants
FONT, SCALE, MARGIN = cv2.FONT_HERSHEY_SIMPLEX, 0.6, 8
BAND_COLOR = (24, 24, 24)
WHITE, GREEN, RED = (235, 235, 235), (110, 230, 110), (255, 120, 100)


def _width(text: str) -> int:
    return cv2.getTextSize(text, FONT, SCALE, 1)[0][0]


def fit(text: str, width: int) -> str:
    """``text`` cut to ``width`` pixels, ending in "..." where cut."""
    if _width(text) <= width:
        return text
    while text and _width(text + "...") > width:
        text = text[:-1]
    return text.rstrip() + "..."


def wrap(text: str, width: int, rows: int) -> list[str]:
    """``text`` broken at spaces into at most ``rows`` lines of ``width`` pixels; the last line is cut if it must."""
    lines: list[str] = []
    for word in text.split():
        if lines and _width(f"{lines[-1]} {word}") <= width:
            lines[-1] = f"{lines[-1]} {word}"
        else:
            lines.append(word)
    if len(lines) > rows:
        lines[rows - 1] = " ".join(lines[rows - 1 :])
    return [fit(line, width) for line in lines[:rows]]


def caption(frame: np.ndarray, lines: Sequence[str], colors: Sequence[tuple[int, int, int]] = ()) -> np.ndarray:
    """``frame`` (H, W, 3 uint8) with a dark strip of ``BAND_HEIGHT`` rows below it holding ``lines`` (the first
    ``ROWS``, each cut to the width), line i in ``colors[i]`` (default white)."""
    h, w = frame.shape[:2]
    out = np.empty((h + BAND_HEIGHT, w, 3), dtype=np.uint8)
    out[:h] = frame
    out[h:] = BAND_COLOR
    for i, line in enumerate(lines[:ROWS]):
        color = colors[i] if i < len(colors) else WHITE
        y = h + (i + 1) * LINE_HEIGHT - 4
        cv2.putText(out, fit(line, w - 2 * MARGIN), (MARGIN, y), FONT, SCALE, color, 1, cv2.LINE_AA)
    return out


def header(task: str, variation: int | None, who: str, seed: int) -> str:
    """The caption's first line: ``StackBlocks var 19 | oracle | seed 20000000``."""
    return f"{short_name(task)} var {variation} | {who} | seed {seed}"


def outcome_text(success: bool, decisions: int, budget: int, failure: str = "") -> str:
    """The episode's end in words: its success, or its failure with the reason (``EpisodeResult.failure``)."""

    def count(n: int) -> str:
        return f"{n} decision{'s' * (n != 1)}"

    if success:
        return f"success in {count(decisions)}"
    if failure:
        return f"failure at decision {decisions}: {failure}"
    if decisions >= budget:
        return f"failure: the budget of {count(budget)} ran out"
    return f"failure: the policy stopped after {count(decisions)}"


def final_caption(header: str, text: str, success: bool, width: int) -> tuple[list[str], list[tuple[int, int, int]]]:
    """The last frame's lines and colours: ``header`` and the outcome ``text`` wrapped into the other rows."""
    body = wrap(text, width - 2 * MARGIN, ROWS - 1)
    return [header, *body], [WHITE, *[GREEN if success else RED] * len(body)]


def write_video(
    path: Path,
    frames: Sequence[np.ndarray],
    captions: Sequence[Sequence[str]],
    final: Sequence[str],
    final_colors: Sequence[tuple[int, int, int]] = (),
    fps: int = FPS,
    hold_seconds: float = HOLD_SECONDS,
) -> int:
    """Writes ``frames`` (at least one), frame i captioned with ``captions[i]``, then the last frame captioned with
    ``final`` for ``hold_seconds``, as an mp4 at ``path``; returns the frames written. The file appears whole or not
    at all: a rerun takes an existing video as done (``evaluate._missing_videos``)."""
    if not frames:
        raise ValueError(f"{path}: a video needs at least one frame")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")  # the suffix tells imageio the format
    held = caption(frames[-1], final, final_colors)
    hold = max(1, round(hold_seconds * fps))
    try:
        writer = imageio.get_writer(tmp, fps=fps)
        try:
            for frame, lines in zip(frames, captions, strict=True):
                writer.append_data(caption(frame, lines))
            for _ in range(hold):
                writer.append_data(held)
        finally:
            writer.close()  # waits for ffmpeg to finish the file; a with block skips this on an error
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, path)
    return len(frames) + hold


class FrameRecorder(gym.Wrapper):
    """Keeps every ``every``-th rendered frame of the steps taken through it and the decision each belongs to
    (``decision``, which whoever drives the episode sets: ``rollout.run_batch``, the demonstration recorder)."""

    def __init__(self, env: gym.Env, every: int = 4):
        super().__init__(env)
        self.every, self.count, self.frames, self.decisions, self.decision = every, 0, [], [], 0

    def step(self, action):
        out = self.env.step(action)
        self.count += 1
        if self.count % self.every == 0:
            self.capture()
        return out

    def capture(self) -> None:
        self.frames.append(self.env.render()[0].cpu().numpy())
        self.decisions.append(self.decision)

    def save(self, path: Path, header: str, end: str, success: bool, budget: int = 0) -> int:
        """Writes the frames kept so far plus one of the end state (so an episode of no step still has one) as
        ``path``: each captioned with ``header`` and its decision (of ``budget``, when given), the last held with
        the outcome ``end``."""
        self.capture()
        of = f" / {budget}" if budget else ""
        captions = [[header, f"decision {k}{of}"] for k in self.decisions]
        lines, colors = final_caption(header, end, success, self.frames[-1].shape[1])
        return write_video(path, self.frames, captions, lines, colors)

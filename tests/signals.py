"""Synthetic gripper and joint-velocity signals with known interaction boundaries, for the decomposer tests."""

import numpy as np


def synthetic(cycles, T=None, noise=0.0, end_holding=False, seed=0):
    """Signals of pick-place cycles: (move, rest, close, hold, open) with known contact/release frames.
    Returns command (T,), opening (T+1,), qvel (T+1, 7), true events."""
    rng = np.random.default_rng(seed)
    cmd, opening, speed, events = [], [0.08], [0.0], []
    for k, (move, rest, hold) in enumerate(cycles):
        for _ in range(move):
            cmd.append(1.0), opening.append(0.08), speed.append(0.5)
        for _ in range(rest):
            cmd.append(1.0), opening.append(0.08), speed.append(0.0)
        for i in range(3):  # fingers close in 2 steps, then touch
            cmd.append(-1.0), opening.append(max(0.08 - 0.016 * (i + 1), 0.05)), speed.append(0.0)
        events.append(dict(step=len(opening) - 2, type="grasp"))
        last = end_holding and k == len(cycles) - 1
        for _ in range(hold):
            cmd.append(-1.0), opening.append(0.05), speed.append(0.4)
        if last:
            break
        for i in range(3):
            cmd.append(1.0), opening.append(min(0.05 + 0.015 * (i + 1), 0.08)), speed.append(0.0)
        events.append(dict(step=len(opening) - 3, type="release"))
    for _ in range(0 if end_holding else 10):
        cmd.append(1.0), opening.append(0.08), speed.append(0.5)
    opening = np.array(opening) + rng.normal(0, noise * 1e-3, len(opening))
    qvel = np.zeros((len(speed), 7))
    qvel[:, 0] = np.array(speed) + np.abs(rng.normal(0, noise * 0.01, len(speed)))
    return np.array(cmd), opening, qvel, events

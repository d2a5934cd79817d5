"""Pictures of what the package produces: point clouds coloured by instance."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402


def _true_scale(ax, xyz: np.ndarray) -> None:
    """One metre is as long on every axis (matplotlib otherwise stretches the flat z range)."""
    ax.set_box_aspect(np.maximum(np.ptp(xyz.astype(np.float32), 0), 1e-3))


def plot_point_cloud(
    xyz: np.ndarray, seg: np.ndarray, id_map: dict[int, tuple[str, str]], path: Path, title: str = ""
) -> Path:
    """Saves a 3D scatter of ``xyz`` (N, 3) coloured by instance id, with a legend of object names."""
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("tab20")
    for k, seg_id in enumerate(np.unique(seg)):
        m = seg == seg_id
        name = id_map.get(int(seg_id), (f"id {seg_id}", ""))[0]
        ax.scatter(*xyz[m].astype(np.float32).T, s=2, color=cmap(k % 20), label=f"{name} ({m.sum()})")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=35, azim=-150)
    _true_scale(ax, xyz)
    for axis, bins in ((ax.xaxis, 4), (ax.yaxis, 4), (ax.zaxis, 3)):  # the flat z axis has room for few labels
        axis.set_major_locator(MaxNLocator(bins, steps=[1, 2, 5, 10]))
    ax.tick_params(labelsize=8, pad=2)
    ax.legend(loc="upper left", fontsize=7, markerscale=4)
    ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


STAGE_COLORS = {"pre-contact": "#9ecae1", "grasping": "#fdae6b", "post-contact": "#a1d99b"}


def plot_timeline(
    opening: np.ndarray, speed: np.ndarray, phases: list, true_events: list[dict], path: Path, title: str = ""
) -> Path:
    """Gripper opening and joint-velocity norm over the frames, the phases as bands, the true events as lines."""
    fig, ax = plt.subplots(figsize=(12, 3.6))
    for p in phases:
        ax.axvspan(p.start - 0.5, p.end + 0.5, color=STAGE_COLORS[p.stage], alpha=0.6, lw=0)
    ax.plot(opening, color="black", lw=1.2, label="gripper opening (m)")
    ax.set_ylabel("gripper opening (m)")
    ax.set_xlabel("frame")
    ax2 = ax.twinx()
    ax2.plot(speed, color="tab:purple", lw=0.8, label="|joint velocity| (rad/s)")
    ax2.set_ylabel("|joint velocity| (rad/s)")
    for ev in true_events:
        ax.axvline(ev["step"], color="tab:red" if ev["type"] == "grasp" else "tab:blue", ls="--", lw=1)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c, alpha=0.6) for c in STAGE_COLORS.values()]
    handles += [plt.Line2D([], [], color="tab:red", ls="--"), plt.Line2D([], [], color="tab:blue", ls="--")]
    labels = [*STAGE_COLORS, "true grasp", "true release"]
    ax.legend(handles, labels, loc="upper center", ncol=5, fontsize=8, bbox_to_anchor=(0.5, 1.18))
    ax.set_xlim(0, len(opening) - 1)
    ax.set_title(title, fontsize=9, loc="left")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_label_pair(xyz_a: np.ndarray, xyz_b: np.ndarray, label, path: Path, sample: int = 20, title: str = "") -> Path:
    """The two clouds of a labelled pair side by side: the invariant region in red, a sample of the
    correspondences as same-coloured large markers in both."""
    fig = plt.figure(figsize=(12, 5.5))
    rng = np.random.default_rng(0)
    pick = label.pairs[rng.permutation(len(label.pairs))[:sample]] if len(label.pairs) else np.zeros((0, 2), int)
    cmap = plt.get_cmap("tab20")
    for col, (xyz, mask, name) in enumerate(
        ((xyz_a, label.mask_a, label.region_a), (xyz_b, label.mask_b, label.region_b))
    ):
        ax = fig.add_subplot(1, 2, col + 1, projection="3d")
        xyz = xyz.astype(np.float32)
        ax.scatter(*xyz[~mask].T, s=1, color="0.75")
        ax.scatter(*xyz[mask].T, s=3, color="tab:red", label=f"invariant region: {name}")
        for i, idx in enumerate(pick[:, col]):
            ax.scatter(*xyz[idx], s=40, color=cmap(i % 20), edgecolor="black", linewidth=0.4)
        ax.view_init(elev=35, azim=-150)
        _true_scale(ax, xyz)
        ax.set_title(f"demo {'ab'[col]}", fontsize=9)
        ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(title, fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path

"""Pictures of what the package produces: point clouds coloured by instance."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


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
    lo, hi = xyz.min(0), xyz.max(0)
    span = float((hi - lo).max()) / 2
    mid = (hi + lo) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(max(mid[2] - span, 0), mid[2] + span)
    ax.legend(loc="upper left", fontsize=7, markerscale=4)
    ax.set_title(title)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path

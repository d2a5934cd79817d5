"""Convex decomposition of generated meshes with coacd, cached on disk by the builder's parameters.

Physics needs convex pieces for dynamic bodies; a concave generated mesh (a cup, a tray) is split once with
coacd and the pieces are stored under ``<cache>/coacd/<name>-<hash of the parameters>/``. Later builds, in any
process, load the pieces instead of decomposing again (coacd takes seconds to minutes per mesh).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import coacd
import numpy as np
import trimesh

from manilong_ms.cache import cache_dir

COACD_VERSION = 1  # bump when the decomposition settings below change
coacd.set_log_level("error")  # its per-iteration progress lines would drown a run's own output


def _key(name: str, params: dict) -> str:
    blob = json.dumps(dict(params, _coacd=COACD_VERSION), sort_keys=True, default=str).encode()
    return f"{name}-{hashlib.sha256(blob).hexdigest()[:16]}"


def convex_parts(name: str, params: dict, make_mesh, threshold: float = 0.05) -> list[Path]:
    """Paths of the convex pieces (.obj) of the mesh ``make_mesh()`` built from ``params``.

    ``params`` must determine the mesh completely: it is the cache key. Pieces are written to a temporary
    folder and moved in place, so an interrupted decomposition never leaves a partial cache entry."""
    out = cache_dir() / "coacd" / _key(name, params)
    if not out.is_dir():
        mesh: trimesh.Trimesh = make_mesh()
        parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), threshold=threshold, seed=0)
        tmp = out.with_name(out.name + f".tmp{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for i, (verts, faces) in enumerate(parts):
            trimesh.Trimesh(np.asarray(verts), np.asarray(faces)).export(tmp / f"part_{i:03d}.obj")
        (tmp / "params.json").write_text(json.dumps(params, sort_keys=True, default=str))
        try:
            tmp.rename(out)
        except OSError:  # another process cached it first
            shutil.rmtree(tmp, ignore_errors=True)
    return sorted(out.glob("part_*.obj"))

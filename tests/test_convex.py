import numpy as np
import pytest
import trimesh

from manilong_ms.assets import convex


def _u_shape():
    """A concave U (a base and two walls, 10 x 7 cm, 4 cm deep), one watertight extrusion: coacd splits it in about
    2 s, where three overlapping boxes made it repair the mesh first (20-40 s)."""
    outline = np.array(
        [(-0.05, 0), (0.05, 0), (0.05, 0.01), (0.05, 0.07), (0.04, 0.07), (0.04, 0.01), (-0.04, 0.01), (-0.04, 0.07)]
        + [(-0.05, 0.07), (-0.05, 0.01)]
    )
    triangles = np.array([(0, 1, 2), (0, 2, 5), (0, 5, 6), (0, 6, 9), (5, 2, 3), (5, 3, 4), (9, 6, 7), (9, 7, 8)])
    return trimesh.creation.extrude_triangulation(outline, triangles, 0.04)


@pytest.mark.slow
def test_decomposition_splits_a_concave_mesh_and_is_cached_by_parameters():
    calls = []

    def make():
        calls.append(1)
        return _u_shape()

    params = dict(width=0.10, wall=0.01)
    first = convex.convex_parts("u_shape", params, make)
    assert len(first) >= 2, "a U cannot be one convex piece"
    for p in first:
        assert trimesh.load(p, force="mesh").is_convex
    again = convex.convex_parts("u_shape", params, make)
    assert again == first and len(calls) == 1, "same parameters must reuse the cache"
    convex.convex_parts("u_shape", dict(params, wall=0.012), make)
    assert len(calls) == 2, "different parameters must decompose again"

import pytest
import trimesh

from manilong_ms.assets import convex


def _u_shape():
    """A concave U: a base plate and two walls, one watertight mesh."""
    parts = [
        trimesh.creation.box([0.10, 0.04, 0.01], trimesh.transformations.translation_matrix([0, 0, 0.005])),
        trimesh.creation.box([0.01, 0.04, 0.06], trimesh.transformations.translation_matrix([-0.045, 0, 0.04])),
        trimesh.creation.box([0.01, 0.04, 0.06], trimesh.transformations.translation_matrix([0.045, 0, 0.04])),
    ]
    return trimesh.util.concatenate(parts)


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

"""Geometric registration of a demo frame's invariant region onto the live cloud: where did that part of the scene
move? The ``registration`` pose estimator of ManiLong-Shot (``policy.estimators``), with open3d's KD-trees,
clustering and ICP.

1. **Candidates wherever the object moved.** The live cloud is split into segments (open3d's DBSCAN); each segment
   whose extent could hold the region is a candidate place, and so is where the region was in the demo. The
   demo's context (its cloud within ``context`` of the region, the region included) is placed at each candidate
   under ``yaws`` turns about the vertical and brought onto the live cloud by point-to-point ICP: the context,
   not the bare region, so that same-shape distractors (three identical drawer fronts, same-colour cubes) differ
   by what lies around them.
2. **4 degrees of freedom.** Table-top objects move by a turn about the vertical and a translation; every ICP
   result is projected onto that (its yaw kept, the region's centroid where ICP put it). Free 6-DoF fits flip
   small or flat regions.
3. **Refinement on the region**: ICP of the region alone from the best context hypotheses, projected again.
4. **Choice.** The region's fitness (the share of its points with a live point within ``inlier``) decides;
   hypotheses within ``tie`` of the best are equal, as symmetric objects (a cube a quarter turn off, a cup at any
   angle) and same-shape distractors give, and of those the one that moves the region least wins (its
   translation plus ``turn_cost`` metres per radian).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d

_ICP = o3d.pipelines.registration


@dataclass(frozen=True)
class RegistrationConfig:
    """Registration parameters (metres, radians)."""

    voxel: float = 0.005
    """both clouds are voxel-downsampled to this before registration"""
    context: float = 0.05
    """the demo points within this of the region form its context"""
    segment_eps: float = 0.02
    """DBSCAN's neighbourhood radius for the live segments"""
    yaws: int = 12
    """turns about the vertical tried at each candidate place (evenly spaced)"""
    coarse_distance: float = 0.03
    """ICP's correspondence distance for the context"""
    fine_distance: float = 0.01
    """ICP's correspondence distance for the region"""
    inlier: float = 0.006
    """a region point with a live point this near after registration is an inlier (fitness)"""
    tie: float = 0.05
    """hypotheses whose fitness is within this of the best are equally good"""
    turn_cost: float = 0.05
    """metres of translation a radian of turn counts as when the least motion breaks a tie"""
    refine: int = 4
    """context hypotheses refined on the region"""


@dataclass(frozen=True)
class RegionRegistration:
    """The motion of the region from the demo frame to the live scene (live = ``transform`` demo), with its
    evidence."""

    transform: np.ndarray
    """(4, 4)"""
    fitness: float
    """share of the region's points with a live point within ``inlier``"""
    rmse: float
    """metres: root mean square distance of those inliers"""
    candidates: int
    """candidate places tried"""


def _cloud(xyz: np.ndarray, voxel: float) -> o3d.geometry.PointCloud:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, dtype=np.float64)))
    return pcd.voxel_down_sample(voxel) if voxel > 0 else pcd


def _yaw_about(yaw: float, pivot: np.ndarray, to: np.ndarray) -> np.ndarray:
    """The transform turning by ``yaw`` about the vertical through ``pivot`` and moving ``pivot`` to ``to``."""
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = to - T[:3, :3] @ pivot
    return T


def four_dof(T: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """``T`` projected onto a turn about the vertical and a translation: its yaw, with ``pivot`` (the region's
    centroid) sent where ``T`` sends it."""
    yaw = math.atan2(T[1, 0] - T[0, 1], T[0, 0] + T[1, 1])
    return _yaw_about(yaw, pivot, T[:3, :3] @ pivot + T[:3, 3])


def motion_cost(T: np.ndarray, pivot: np.ndarray, turn_cost: float) -> float:
    """How far ``T`` moves the region: its centroid's translation plus ``turn_cost`` metres per radian of turn."""
    angle = math.acos(float(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1.0, 1.0)))
    return float(np.linalg.norm(T[:3, :3] @ pivot + T[:3, 3] - pivot)) + turn_cost * angle


def _fitness(
    source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud, T: np.ndarray, inlier: float
) -> tuple[float, float]:
    result = _ICP.evaluate_registration(source, target, inlier, T)
    return float(result.fitness), float(result.inlier_rmse)


def _icp(source, target, T: np.ndarray, distance: float, pivot: np.ndarray) -> np.ndarray:
    result = _ICP.registration_icp(
        source,
        target,
        distance,
        T,
        _ICP.TransformationEstimationPointToPoint(),
        _ICP.ICPConvergenceCriteria(1e-6, 1e-6, 30),
    )
    return four_dof(np.asarray(result.transformation), pivot)


def candidate_places(live: o3d.geometry.PointCloud, region_extent: float, cfg: RegistrationConfig) -> list[np.ndarray]:
    """Centroids of the live cloud's segments that could hold a region ``region_extent`` across (their extent at
    least half of it)."""
    labels = np.asarray(live.cluster_dbscan(cfg.segment_eps, min_points=5))
    xyz = np.asarray(live.points)
    places = []
    for label in range(labels.max() + 1):
        points = xyz[labels == label]
        if np.linalg.norm(points.max(0) - points.min(0)) >= 0.5 * region_extent:
            places.append(points.mean(0))
    return places


def register_region(
    region_xyz: np.ndarray,
    demo_xyz: np.ndarray,
    live_xyz: np.ndarray,
    cfg: RegistrationConfig = RegistrationConfig(),
    places: list[np.ndarray] | None = None,
) -> RegionRegistration:
    """Registers the region (its points in the demo frame, ``region_xyz`` (n, 3)) onto the live cloud
    (``live_xyz`` (m, 3)), its context taken from the demo frame's whole cloud ``demo_xyz``. ``places``: where
    to look for the region's centroid (default: where it was in the demo, and every live segment that could hold
    it)."""
    if len(region_xyz) == 0 or len(live_xyz) == 0:
        raise ValueError(f"registration needs points: the region has {len(region_xyz)}, the live cloud {len(live_xyz)}")
    region = _cloud(region_xyz, cfg.voxel)
    pivot = np.asarray(region.points).mean(0)
    demo = _cloud(demo_xyz, 0.0)
    tree = o3d.geometry.KDTreeFlann(region)
    near = [tree.search_radius_vector_3d(p, cfg.context)[0] > 0 for p in demo.points]
    context = _cloud(np.concatenate([region_xyz, np.asarray(demo_xyz)[near]]), cfg.voxel)
    live = _cloud(live_xyz, cfg.voxel)
    extent = float(np.linalg.norm(np.ptp(np.asarray(region.points), axis=0)))
    if places is None:
        places = [pivot, *candidate_places(live, extent, cfg)]
    coarse = []
    for place in places:
        for i in range(cfg.yaws):
            T = _icp(context, live, _yaw_about(2 * math.pi * i / cfg.yaws, pivot, place), cfg.coarse_distance, pivot)
            coarse.append((_fitness(context, live, T, cfg.inlier)[0], T))
    best_context = max(h[0] for h in coarse)
    # the refined hypotheses: the context's equals, least motion first, as many as ``refine``, and the best fit
    equals = sorted(
        (h for h in coarse if h[0] >= best_context - cfg.tie), key=lambda h: motion_cost(h[1], pivot, cfg.turn_cost)
    )
    hypotheses = []
    for context_fitness, T in [*equals[: cfg.refine], max(coarse, key=lambda h: h[0])]:
        T = _icp(region, live, T, cfg.fine_distance, pivot)
        fitness, rmse = _fitness(region, live, T, cfg.inlier)
        hypotheses.append((fitness, context_fitness >= best_context - cfg.tie, rmse, T))
    best = max(h[0] for h in hypotheses)
    equal = [h for h in hypotheses if h[0] >= best - cfg.tie and h[1]] or [max(hypotheses, key=lambda h: h[0])]
    fitness, _, rmse, T = min(equal, key=lambda h: motion_cost(h[3], pivot, cfg.turn_cost))
    return RegionRegistration(transform=T, fitness=fitness, rmse=rmse, candidates=len(places))

"""Geometric registration of a demo frame's invariant region onto the live cloud: where did that part of the scene
move? The ``registration`` and ``hybrid`` pose estimators of ManiLong-Shot (``--matcher``), with open3d's
clustering and ICP.

1. **Candidates wherever the object moved.** Where the region was in the demo, and the centroid of every live
   segment (open3d's DBSCAN, of the whole cloud and of the live points of the region's median colour) whose
   extent could hold the region. At each, the demo's context (its cloud within ``context`` of the region, the
   region included, downsampled to ``context_voxel``, or coarser down to ``context_points``) is started under
   ``yaws`` turns about the vertical and brought onto the live cloud by point-to-point ICP: the context, not the
   bare region, so that same-shape objects differ by what lies around them. Of a place's turns, the best fits, and
   of those the least turn, stand for the place.
2. **4 degrees of freedom.** Table-top objects move by a turn about the vertical and a translation; every ICP
   result is projected onto that (its yaw kept, the region's centroid where ICP put it). Free 6-DoF fits flip
   small or flat regions.
3. **Refinement on the region**: ICP of the region alone from every place, projected again.
4. **Choice.** The region's fitness (the share of its points with a live point within ``inlier``) decides which fits
   hold its shape: those within ``fits`` of the best, as symmetric objects (a cube a quarter turn off, a cup at any
   angle) and same-shape objects give, and as other objects hide parts of identical ones from the cameras. A fit that
   puts the region at a place it is not (``occupied``: the policy passes where the demo's hand takes what it goes to
   pick, unless the demo's region was there) is another object
   (StackCups' third cup is not the stack, its first not the base) and is dropped while another fit stands. Where
   the live hand put an object down (``put_down``) is known, not estimated: a fit there is dropped whatever its
   fitness while any hypothesis lies elsewhere (EmptyContainer's second object, another shape than the first in
   the live layout, fits worse than the first one, put down in the small tray). A fit
   whose inliers are mostly of a colour that another object of the demo has, and the region has not (``claimed``), is
   that other object and is dropped while another fit stands: StackCups' base cup keeps its colour while the cups to
   pick get new ones. Of those left, the ones within ``tie`` of the best fitness plus colour fitness (the share of
   points whose live point also matches in colour) are kept: a cube like the target's but of another colour is a
   worse fit, and a target partly hidden still a better one. Colour only adds to the shape, as a task may give its
   other objects new colours in every layout (StackCups' cups 1 and 3). Of those, the ones whose context fits within
   ``tie`` of the best are kept: same-shape, same-colour parts of a fixture differ by what lies around them. Of what
   is left, the one that moves the region least wins (its translation plus ``turn_cost`` metres per radian): least
   from the demo, or, given a ``prior`` (the policy passes the previous decision's motion when this decision imitates
   the next demo frame: the same interaction goes on), least from where the prior puts it, so that among same-shape
   objects the one the interaction started on stays chosen.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from manilong_ms.geometry import yaw_about

_ICP = o3d.pipelines.registration


@dataclass(frozen=True)
class RegistrationConfig:
    """Registration parameters (metres, radians)."""

    voxel: float = 0.005
    """both clouds are voxel-downsampled to this before registration"""
    context_voxel: float = 0.02
    """the context is downsampled to this for the coarse ICP (its turns at every place cost most of the time)"""
    context_points: int = 400
    """and coarser (by 1.25x steps) while it has more points than this: a region that is a whole chest of drawers
    has some 1700 points at 2 cm, and its coarse turns took 4x the time"""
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
    color: float = 0.25
    """an inlier whose live point's RGB (0-1) is also within this (Euclidean) of its own counts for the colour
    fitness, which breaks ties between equally good fits: a cube like the target's but of another colour is a
    worse one"""
    tie: float = 0.05
    """of the fits that hold the region's shape, those within this of the best fitness plus colour fitness are
    equally good, and of those, the ones whose context fits within this of the best"""
    turn_cost: float = 0.05
    """metres of translation a radian of turn counts as when the least motion breaks a tie"""
    fits: float = 0.1
    """hypotheses whose fitness is within this of the best fit the region's shape (identical cubes seen from
    different sides differ by up to 0.08)"""
    claimed: float = 0.5
    """of equally good fits, one whose inliers are over this share of another demo object's colour (and not the
    region's) is that object, and is dropped while another fit is not"""
    occupied: float = 0.06
    """metres, horizontally: of the fits that hold the region's shape, one that puts the region's centroid this near
    a place it is not (``register_region``'s ``occupied``) is another object, and is dropped while another fit is
    not"""
    region_eps: float = 0.025
    """``contact_region``: DBSCAN's neighbourhood radius for the demo cloud's segments; wider than ``segment_eps``,
    as the region network's 2048 demo points are sparser than the live cloud (at 2 cm a grocery box or the safe
    falls apart into fragments)"""
    min_segment: int = 32
    """``contact_region``: a segment of fewer points is a fragment (a handle's few points), not an object"""
    fragment_reach: float = 0.10
    """``contact_region``: a segment of fewer than ``min_object`` points that is this far or further from the contact
    is a fragment of a large fixture, not the object interacted with: the demo's 2048 points break an oven's body
    seen at a grazing angle into a hundred of them, and the one taken for the tray's grasp lay 50 cm below it"""
    min_object: int = 64
    fixture_reach: float = 0.25
    """``contact_region``: a segment of fewer than ``min_fixture`` points this far from the contact is a part of a
    fixture too: the oven's floor taken for the door's push, 43 cm below it"""
    min_fixture: int = 300
    structure_eps: float = 0.05
    """``contact_region``: DBSCAN's neighbourhood radius at which a fixture's fragments join into one segment"""
    held_radius: float = 0.04
    """``contact_region``: a segment with a point this near the closed gripper's TCP is what the hand holds"""
    grasp_fitness: float = 0.9
    """``grasp_offset``: the least share of the demo's held points that must land on the live held object (a bulb
    or a ring in the hand fits at 0.9-0.99; the shape sorter's small shapes at 0.4-0.9, and correcting those lost
    more placements than it won)"""
    grasp_offset: float = 0.01
    """``grasp_offset``: metres; a larger offset in the hand is another grasp, not a slip"""
    grasp_turn: float = 0.26
    """``grasp_offset``: radians (15 deg); a larger turn in the hand is another grasp (a symmetric shape taken by
    another face), not a slip"""
    axis_points: int = 24
    """``vertical_axis``: the fewest wall points (normal within 60 deg of horizontal) a surface of revolution is
    told from"""
    axis_normals: int = 10
    """``vertical_axis``: the neighbours each point's normal is estimated from"""
    axis_spread: float = 0.2
    """``vertical_axis``: the most the wall's normals may pass the axis by, median, as a share of the wall's median
    radius: a cylinder's pass it by the normals' noise (0.03-0.1), a box's faces by half their width (0.5)"""
    axis_radius: float = 0.1
    """``vertical_axis``: metres; a wider wall is a fixture's, not an object's turned on the table"""
    axis_arc: float = math.pi / 2
    """``vertical_axis``: radians of the circle the wall must span about the axis"""
    axis_step: float = 0.02
    """``vertical_axis``: metres between the heights at which the wall's radius is free (a cup's taper, a bottle's
    shoulder) when the axis is fitted to the wall's points"""
    axis_fit: float = 0.04
    """``vertical_axis``: the most the wall's points may lie off that surface, median, as a share of its radius: a
    cup's, a jar's, a bottle's lie 1-3 % off, a cube's 9-11 %, a mug's with its handle 8-10 %"""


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


def _cloud(xyz: np.ndarray, voxel: float, rgb: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(xyz, dtype=np.float64)))
    if rgb is not None:
        pcd.colors = o3d.utility.Vector3dVector(np.asarray(rgb, dtype=np.float64) / 255.0)
    return pcd.voxel_down_sample(voxel) if voxel > 0 else pcd


class _Live:
    """The live cloud with a KD-tree, for fitness: which share of a moved cloud lands on it (same colour)."""

    def __init__(self, pcd: o3d.geometry.PointCloud, cfg: RegistrationConfig):
        self.pcd, self.cfg = pcd, cfg
        self.xyz, self.rgb = np.asarray(pcd.points), np.asarray(pcd.colors) if pcd.has_colors() else None
        self.tree = cKDTree(self.xyz)

    def fitness(
        self, source: o3d.geometry.PointCloud, T: np.ndarray, claims: cKDTree | None = None
    ) -> tuple[float, float, float, float]:
        """(fitness, colour fitness, inlier RMSE, claimed) of ``source`` moved by ``T``: the share of its points with
        a live point within ``inlier``, the share whose live point also has its colour (0 without colours), and the
        share of inliers whose live point has instead a colour of ``claims`` (other demo objects' colours)."""
        xyz = np.asarray(source.points) @ T[:3, :3].T + T[:3, 3]
        distance, index = self.tree.query(xyz, distance_upper_bound=self.cfg.inlier)
        inlier = np.isfinite(distance)
        if not inlier.any():
            return 0.0, 0.0, 0.0, 0.0
        same = np.zeros_like(inlier)
        claimed = 0.0
        if self.rgb is not None and source.has_colors():
            live = self.rgb[index[inlier]]
            same[inlier] = np.linalg.norm(live - np.asarray(source.colors)[inlier], axis=1) <= self.cfg.color
            if claims is not None:
                other = np.isfinite(claims.query(live, distance_upper_bound=self.cfg.color)[0])
                claimed = float((other & ~same[inlier]).mean())
        rmse = float(np.sqrt(np.mean(distance[inlier] ** 2)))
        return float(inlier.mean()), float(same.mean()), rmse, claimed


def four_dof(T: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """``T`` projected onto a turn about the vertical and a translation: its yaw, with ``pivot`` (the region's
    centroid) sent where ``T`` sends it."""
    yaw = math.atan2(T[1, 0] - T[0, 1], T[0, 0] + T[1, 1])
    return yaw_about(yaw, pivot, T[:3, :3] @ pivot + T[:3, 3])


def motion_cost(T: np.ndarray, pivot: np.ndarray, turn_cost: float, prior: np.ndarray | None = None) -> float:
    """How far ``T`` moves the region from where ``prior`` (default: no motion) puts it: its centroid's
    translation plus ``turn_cost`` metres per radian of turn."""
    prior = np.eye(4) if prior is None else prior
    relative = T[:3, :3] @ prior[:3, :3].T
    angle = math.acos(float(np.clip((np.trace(relative) - 1) / 2, -1.0, 1.0)))
    moved, expected = T[:3, :3] @ pivot + T[:3, 3], prior[:3, :3] @ pivot + prior[:3, 3]
    return float(np.linalg.norm(moved - expected)) + turn_cost * angle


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


def _claims(
    region: o3d.geometry.PointCloud, others_xyz: np.ndarray, others_rgb: np.ndarray, cfg: RegistrationConfig
) -> cKDTree | None:
    """The colours (0-1) of the demo's other objects (its points beyond ``context`` of the region) that are not the
    region's own (none within ``color`` of a region point's), quantised; None when there are none."""
    if not len(others_xyz):
        return None
    colors = np.unique(np.round(np.asarray(others_rgb, np.float64) / 255.0 * 16) / 16, axis=0)
    own = cKDTree(np.asarray(region.colors))
    colors = colors[~np.isfinite(own.query(colors, distance_upper_bound=cfg.color)[0])]
    return cKDTree(colors) if len(colors) else None


def candidate_places(
    live: o3d.geometry.PointCloud, region: o3d.geometry.PointCloud, cfg: RegistrationConfig
) -> list[np.ndarray]:
    """Where the region may have gone: the centroids of the live cloud's segments (DBSCAN) that could hold it
    (their extent at least half the region's), of the whole cloud and, with colours, of the live points of the
    region's median colour (an object that now touches others of other colours is a segment of its own there)."""
    xyz = np.asarray(region.points)
    extent = float(np.linalg.norm(np.ptp(xyz, axis=0)))
    clouds = [live]
    if live.has_colors() and region.has_colors():
        color = np.median(np.asarray(region.colors), axis=0)
        same = np.linalg.norm(np.asarray(live.colors) - color, axis=1) <= cfg.color
        clouds.append(live.select_by_index(np.flatnonzero(same).tolist()))
    places = []
    for cloud in clouds:
        points, labels = np.asarray(cloud.points), segment_labels(cloud, cfg.segment_eps)
        for label in range(int(labels.max(initial=-1)) + 1):
            segment = points[labels == label]
            if np.linalg.norm(np.ptp(segment, axis=0)) >= 0.5 * extent:
                places.append(segment.mean(0))
    return places


def segment_labels(pcd: o3d.geometry.PointCloud, eps: float) -> np.ndarray:
    """Per point, its segment of the cloud (open3d's DBSCAN, neighbourhood radius ``eps``), -1 for noise."""
    return np.asarray(pcd.cluster_dbscan(eps, min_points=5)) if len(pcd.points) else np.zeros(0, int)


def contact_region(
    xyz: np.ndarray,
    contact: np.ndarray,
    held_at: np.ndarray | None = None,
    cfg: RegistrationConfig = RegistrationConfig(),
) -> np.ndarray:
    """A demo frame's invariant region from the demo's own motion: the segment of its cloud ``xyz`` (n, 3) nearest
    to ``contact`` (3,), where the interaction the frame's motion leads to happens, of those with at least
    ``min_segment`` points and not held (no point within ``held_radius`` of ``held_at``, the TCP while the gripper
    is closed). Where that segment is a far fragment (``fragment_reach``, ``fixture_reach``), the fixture it is a
    fragment of (its segment at ``structure_eps``), which moves as the contact does, unless the hand holds that.
    Returns a mask (n,); all False when no segment qualifies."""
    mask, distance = _nearest_segment(xyz, contact, held_at, cfg.region_eps, cfg)
    size = int(mask.sum())
    fragment = (distance > cfg.fragment_reach and size < cfg.min_object) or (
        distance > cfg.fixture_reach and size < cfg.min_fixture
    )
    if not (mask.any() and fragment):
        return mask
    labels = segment_labels(_cloud(xyz, 0.0), cfg.structure_eps)
    ids, counts = np.unique(labels[mask], return_counts=True)
    label = ids[counts.argmax()]
    fixture = labels == label
    if label < 0 or (held_at is not None and _holds(xyz[fixture], held_at, cfg)):
        return mask
    return fixture


def _nearest_segment(
    xyz: np.ndarray, contact: np.ndarray, held_at: np.ndarray | None, eps: float, cfg: RegistrationConfig
) -> tuple[np.ndarray, float]:
    """The segment (DBSCAN, ``eps``) of at least ``min_segment`` points, not held, nearest to ``contact``, and its
    distance; (all False, inf) when none qualifies."""
    labels = segment_labels(_cloud(xyz, 0.0), eps)
    best, nearest = None, math.inf
    for label in range(int(labels.max(initial=-1)) + 1):
        points = xyz[labels == label]
        if len(points) < cfg.min_segment or (held_at is not None and _holds(points, held_at, cfg)):
            continue
        distance = float(np.linalg.norm(points - contact, axis=1).min())
        if distance < nearest:
            best, nearest = label, distance
    return (labels == best if best is not None else np.zeros(len(xyz), bool)), nearest


def _holds(points: np.ndarray, tcp_at: np.ndarray, cfg: RegistrationConfig) -> bool:
    return bool(np.linalg.norm(points - tcp_at, axis=1).min() < cfg.held_radius)


def held_points(xyz: np.ndarray, tcp_at: np.ndarray, cfg: RegistrationConfig = RegistrationConfig()) -> np.ndarray:
    """What the closed hand holds: the points of the cloud's segment (DBSCAN, ``segment_eps``) with a point within
    ``held_radius`` of the TCP at ``tcp_at`` (3,); (0, 3) when none. Not downsampled: voxel centroids shift with
    the grid by millimetres, as much as an insertion's play."""
    points = np.asarray(xyz, np.float64)
    labels = segment_labels(_cloud(points, 0.0), cfg.segment_eps)
    for label in range(int(labels.max(initial=-1)) + 1):
        segment = points[labels == label]
        if _holds(segment, tcp_at, cfg):
            return segment
    return np.zeros((0, 3))


def grasp_offset(
    demo_xyz: np.ndarray,
    demo_tcp: np.ndarray,
    live_xyz: np.ndarray,
    live_tcp: np.ndarray,
    cfg: RegistrationConfig = RegistrationConfig(),
) -> np.ndarray:
    """Where the held object sits in the live hand against the demo's: ``D`` (4, 4) with, in the TCP's frame, live
    object = ``D`` demo object, from point-to-plane ICP (6-DoF, from the identity) of the object's points in the demo
    frame's cloud ``demo_xyz`` onto those in the live cloud ``live_xyz`` (TCP poses ``demo_tcp``, ``live_tcp``).
    The identity when the hand holds nothing in either, when fewer than ``grasp_fitness`` of the demo's points land
    on the live object, or when the offset exceeds ``grasp_offset`` metres / ``grasp_turn`` radians: another grasp
    (a symmetric shape taken by another face) or another object, not a slip in the hand; a symmetric object needs no
    turning back to the demo's grasp. A demo action ``A`` while holding becomes ``A D^-1``: the object, not the TCP,
    goes where the demo's went."""
    demo_held = held_points(demo_xyz, demo_tcp[:3, 3], cfg)
    live_held = held_points(live_xyz, live_tcp[:3, 3], cfg)
    if len(demo_held) < cfg.min_segment or len(live_held) < cfg.min_segment:
        return np.eye(4)
    to_demo_hand, to_live_hand = np.linalg.inv(demo_tcp), np.linalg.inv(live_tcp)
    source = _cloud(demo_held @ to_demo_hand[:3, :3].T + to_demo_hand[:3, 3], 0.0)
    target = _cloud(live_held @ to_live_hand[:3, :3].T + to_live_hand[:3, 3], 0.0)
    target.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(16))
    result = _ICP.registration_icp(
        source,
        target,
        cfg.fine_distance,
        np.eye(4),
        _ICP.TransformationEstimationPointToPlane(),
        _ICP.ICPConvergenceCriteria(1e-7, 1e-7, 50),
    )
    D = np.asarray(result.transformation)
    fitness = _Live(target, cfg).fitness(source, D)[0]
    turn = math.acos(float(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1.0, 1.0)))
    if fitness < cfg.grasp_fitness or np.linalg.norm(D[:3, 3]) > cfg.grasp_offset or turn > cfg.grasp_turn:
        return np.eye(4)
    return D


def vertical_axis(xyz: np.ndarray, cfg: RegistrationConfig = RegistrationConfig()) -> np.ndarray | None:
    """Where ``xyz`` (n, 3), a region's points, stands on a vertical axis of revolution: (x, y) of the axis when
    they are a surface of revolution about a vertical (a cup, a bottle, a jar, a bulb), None otherwise. Every
    normal of such a surface meets its axis, so the axis is the vertical line the wall's normals (those not near
    vertical: a lid's top says nothing) pass nearest, by least squares; the wall's points then place it (a circle
    at every height, its radius free every ``axis_step``), as the normals of a sparse cloud are a few degrees
    off. Such an object looks the same at any turn about it, so no registration can say how far it turned: a
    partial view sets the turn it finds."""
    pcd = _cloud(xyz, 0.0)
    if len(pcd.points) < cfg.axis_points:
        return None
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(cfg.axis_normals))
    normals, points = np.asarray(pcd.normals), np.asarray(pcd.points)
    wall = np.linalg.norm(normals[:, :2], axis=1) >= 0.5
    if wall.sum() < cfg.axis_points:
        return None
    p, n = points[wall, :2], normals[wall, :2] / np.linalg.norm(normals[wall, :2], axis=1, keepdims=True)
    # the plan line through p along n passes c by (c - p) x n
    A = np.column_stack([n[:, 1], -n[:, 0]])
    b = (p * A).sum(1)
    centre = np.linalg.lstsq(A, b, rcond=None)[0]
    spread = np.median(np.abs(A @ centre - b))
    radius = float(np.median(np.linalg.norm(p - centre, axis=1)))
    angles = np.sort(np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0]))
    span = 2 * math.pi - float(np.diff(np.append(angles, angles[0] + 2 * math.pi)).max())
    if radius > cfg.axis_radius or spread > cfg.axis_spread * radius or span < cfg.axis_arc:
        return None
    z = points[wall, 2]
    knots = np.linspace(z.min(), z.max(), max(2, math.ceil(np.ptp(z) / cfg.axis_step) + 1))

    def off_wall(params: np.ndarray) -> np.ndarray:
        return np.linalg.norm(p - params[:2], axis=1) - np.interp(z, knots, params[2:])

    fit = least_squares(off_wall, np.concatenate([centre, np.full(len(knots), radius)]))
    return fit.x[:2] if np.median(np.abs(fit.fun)) <= cfg.axis_fit * radius else None


def _away(hypotheses: list[tuple], places: list[np.ndarray], pivot: np.ndarray, distance: float) -> list[tuple]:
    """The hypotheses (their motion is item 4) that put ``pivot`` at least ``distance`` from every (x, y) of
    ``places``."""
    put = np.asarray(places)
    return [h for h in hypotheses if np.linalg.norm(put - (h[4] @ [*pivot, 1])[:2], axis=1).min() >= distance]


def register_region(
    region_xyz: np.ndarray,
    demo_xyz: np.ndarray,
    live_xyz: np.ndarray,
    cfg: RegistrationConfig = RegistrationConfig(),
    places: list[np.ndarray] | None = None,
    region_rgb: np.ndarray | None = None,
    demo_rgb: np.ndarray | None = None,
    live_rgb: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    occupied: list[np.ndarray] | None = None,
    put_down: list[np.ndarray] | None = None,
) -> RegionRegistration:
    """Registers the region (its points in the demo frame, ``region_xyz`` (n, 3)) onto the live cloud
    (``live_xyz`` (m, 3)), its context taken from the demo frame's whole cloud ``demo_xyz``; with the clouds'
    colours (uint8 RGB, all three or none), inliers must also match in colour. ``places``: where to look for the
    region's centroid (default: where it was in the demo, and every live segment that could hold it). ``prior``:
    the motion expected (the previous decision's, when it imitated the demo frame before this one): where it puts
    the region is one more place, and ties go to the least motion from it instead of from the demo. ``occupied``: (x, y)
    of places the region is not at (the caller decides): a fit that puts it within ``cfg.occupied`` of one is
    another object. ``put_down``: (x, y) of places where the live hand put another object down: a hypothesis within
    ``cfg.occupied`` of one is out whatever its fitness, while one lies elsewhere."""
    if len(region_xyz) == 0 or len(live_xyz) == 0:
        raise ValueError(f"registration needs points: the region has {len(region_xyz)}, the live cloud {len(live_xyz)}")
    colored = region_rgb is not None and demo_rgb is not None and live_rgb is not None
    region = _cloud(region_xyz, cfg.voxel, region_rgb if colored else None)
    pivot = np.asarray(region.points).mean(0)
    distance, _ = cKDTree(np.asarray(region.points)).query(
        np.asarray(demo_xyz, np.float64), distance_upper_bound=cfg.context
    )
    near = np.isfinite(distance)
    context_xyz = np.concatenate([region_xyz, np.asarray(demo_xyz)[near]])
    context_rgb = np.concatenate([region_rgb, np.asarray(demo_rgb)[near]]) if colored else None
    voxel = cfg.context_voxel
    context = _cloud(context_xyz, voxel, context_rgb)
    while len(context.points) > cfg.context_points:
        voxel *= 1.25
        context = _cloud(context_xyz, voxel, context_rgb)
    live = _Live(_cloud(live_xyz, cfg.voxel, live_rgb if colored else None), cfg)
    if places is None:
        places = [pivot, *candidate_places(live.pcd, region, cfg)]
    if prior is not None:
        places = [prior[:3, :3] @ pivot + prior[:3, 3], *places]

    def cost(T: np.ndarray) -> float:
        return motion_cost(T, pivot, cfg.turn_cost, prior)

    coarse = []  # per place, of its turns: the best fits of the context, the least motion of those
    for place in places:
        fits = []
        for i in range(cfg.yaws):
            start = yaw_about(2 * math.pi * i / cfg.yaws, pivot, place)
            T = _icp(context, live.pcd, start, cfg.coarse_distance, pivot)
            fits.append((live.fitness(context, T)[0], T))
        top = max(f[0] for f in fits)
        coarse.append(min((f for f in fits if f[0] >= top - cfg.tie), key=lambda f: cost(f[1])))
    claims = _claims(region, np.asarray(demo_xyz)[~near], np.asarray(demo_rgb)[~near], cfg) if colored else None
    hypotheses = []  # refined on the region from every place: (fitness, colour, context fitness, rmse, T, claimed)
    for context_fitness, T in coarse:
        T = _icp(region, live.pcd, T, cfg.fine_distance, pivot)
        fitness, color, rmse, claimed = live.fitness(region, T, claims)
        hypotheses.append((fitness, color, context_fitness, rmse, T, claimed))
    if put_down:  # the object the live hand put there, not the region, however well it fits
        hypotheses = _away(hypotheses, put_down, pivot, cfg.occupied) or hypotheses
    best = max(h[0] for h in hypotheses)
    equal = [h for h in hypotheses if h[0] >= best - cfg.fits]  # those that fit the region's shape
    if occupied:  # another object there, not the region
        equal = _away(equal, occupied, pivot, cfg.occupied) or equal
    # a fit mostly of another demo object's colour is that object (StackCups' base cup keeps its colour)
    equal = [h for h in equal if h[5] <= cfg.claimed] or equal
    best_score = max(h[0] + h[1] for h in equal)  # of those, the best in shape and colour together
    equal = [h for h in equal if h[0] + h[1] >= best_score - cfg.tie]
    best_context = max(h[2] for h in equal)  # of those, the ones whose surroundings fit as well
    equal = [h for h in equal if h[2] >= best_context - cfg.tie]
    fitness, _, _, rmse, T, _ = min(equal, key=lambda h: cost(h[4]))
    return RegionRegistration(transform=T, fitness=fitness, rmse=rmse, candidates=len(places))

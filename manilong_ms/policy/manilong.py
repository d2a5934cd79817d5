"""The ManiLong-Shot policy: decompose the demo, find every decision frame's invariant region once, then per live
decision route to a demo step, find its region in the live cloud, and carry the demo's action by that motion.

Regions (``regions``): ``contact`` (the default) takes the segment of the frame's cloud nearest to where the demo's
motion leads (``registration.contact_region``), ``network`` the region network's prediction (the paper's). The
region is found in the live cloud by the pose estimator (``estimator``): geometric registration (the default), or
the learned matcher and weighted Procrustes (the paper's).

A routed frame's action is carried the way the demo moved (``base.carried_by``): a planned, collision-checked
motion by its region, as above; a gripper-only frame holds the live TCP; a short motion the demo made without
collision checking (approach, lift, pull, retreat) repeats the demo's motion from the live gripper. The last two
need no perception: the object in the hand moves with the gripper, and registering a symmetric or same-shape
region for a lift would swing it by the region's ambiguity. ``relative_moves=False`` (``--no-relative-moves``)
carries every action by its region, as the paper describes. With ``positioning``, a frame carried by its region
while the hand holds something brings the held object, not the TCP, where the demo's went
(``registration.grasp_offset``).

The demo's decision frames are its macro-steps. Phases come from the rule decomposer (or, with
``decompose="vlm"``, from the VLM through ``manilong_ms.vlm``, configured by its environment variables); they decide
which region head runs (pre-contact and grasping: the contact head; post-contact: the positioning network).
Gripper command and collision flag are copied from the routed demo step. Routing chooses among the frames that
have an action (the demo's last frame is left out): the policy never declares itself done, the episode ends on
success, on its decision budget or on a planning failure. (With the last frame included, the SH-trained router
sent unseen long-horizon demos there at their first decisions.) A routed repeat of the frame executed last that
would change nothing (``IDLE_REPEAT``) gives way to the next most probable frame.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import replace
from functools import partial
from pathlib import Path
from typing import Literal

import numpy as np
import torch

from manilong_ms.checkpoint import default_run, load_model
from manilong_ms.decompose import STAGES
from manilong_ms.demos import Demo
from manilong_ms.frames import demo_signals, frame_clouds, previous_collision
from manilong_ms.geometry import poses_near, yaw_about
from manilong_ms.models.routing import robot_state
from manilong_ms.observation import Observation, Segmentation
from manilong_ms.policy.base import (
    DEFAULT_ESTIMATOR,
    DEFAULT_REGIONS,
    ESTIMATORS,
    PERCEPTION,
    REGION_SOURCES,
    Action,
    Estimator,
    HandTurn,
    Policy,
    PolicyOptions,
    RegionSource,
    carried_by,
    demo_table,
    interaction_pose,
    observation_row,
    register_policy,
    relative_pose,
    turned_about_object,
)
from manilong_ms.registration import (
    RegionRegistration,
    RegistrationConfig,
    contact_region,
    grasp_offset,
    register_region,
    vertical_axis,
)
from manilong_ms.tasks.base import ROBOT_BASE
from manilong_ms.vlm import VLMConfig, decompose_vlm

MIN_REGION_POINTS = 16
"""a predicted region smaller than this is replaced by the region head's most probable points"""
ORDER_PRIOR = 0.99
"""routing's prior probability of the demo frame after the last executed one (the others share the rest evenly): the
live episode walks through the demonstration (at 0.9 the SH-trained router sent StackBlocks' later picks back to the
first one's frames, results/README.md)"""
ROUTER_FLOOR = 0.05
"""the router's distribution over the demo frames is mixed with the uniform one at this weight before the prior joins
it: its evidence against a frame is then at most log(1 + n (1 - floor) / floor) nats (6.4 for 33 frames), less than
the order's log(ORDER_PRIOR (n - 1) / (1 - ORDER_PRIOR)) (8.1) for any n. Unbounded, the SH-trained router overrode
the order on tasks it was not trained on with confident mistakes (PutShoesInBox: over 15 nats against the next frame
at most of the lid's decisions, results/README.md). So the order decides wherever the gripper's state allows the
next frame; where it does not, the router chooses among the frames it allows, and it names the runner-up"""
IDLE_REPEAT = (0.01, 5.0)
"""(m, deg): a repeat of the frame executed last whose action would move the TCP less than this and leave the gripper
as it is changes nothing, so the decision takes the next most probable frame. The cloud holds no robot points, so
before contact the scene after an approach looks like the demo's frame before it, and the router can send the
episode back there at every decision (TurnTap stalled so: results/README.md)"""
EMPTY_GRASP_BELOW = 0.001
"""m: a gripper commanded closed whose fingers are nearer than this holds nothing: closed on nothing they meet
(0 m); on a cup's wall they stay 1.8 mm apart. Where the demo's fingers held something at the same frame, the live
grasp missed; where they met too, the demo closed its hand to push (EmptyDishwasher presses its door flat so)"""


def _identity(n: int) -> torch.Tensor:
    return torch.eye(4, dtype=torch.float64).repeat(n, 1, 1)


@register_policy
class ManiLongShotPolicy(Policy):
    name = "manilong"
    routes = True
    """route each live decision to a demo frame (the IMOP baseline steps through them in order instead)"""

    def __init__(
        self,
        region: Path | None = None,
        matcher: Path | None = None,
        router: Path | None = None,
        positioning: bool = True,
        decompose: Literal["rules", "vlm"] = "rules",
        vlm: VLMConfig | None = None,
        device: str = "cpu",
        estimator: Estimator = DEFAULT_ESTIMATOR,
        registration: RegistrationConfig | None = None,
        relative_moves: bool = True,
        regions: RegionSource = DEFAULT_REGIONS,
    ):
        if estimator not in ESTIMATORS:
            raise ValueError(f"unknown pose estimator {estimator!r}; they are {', '.join(ESTIMATORS)}")
        if regions not in REGION_SOURCES:
            raise ValueError(f"unknown region source {regions!r}; they are {', '.join(REGION_SOURCES)}")
        self.device = torch.device(device)
        self.positioning, self.decompose, self.vlm = positioning, decompose, vlm or VLMConfig()
        self.estimator, self.registration = estimator, registration or RegistrationConfig()
        self.relative_moves, self.region_source = relative_moves, regions
        _, self.region_net, region_cfg = load_model(region or default_run("region"), device, "region")
        _, self.matcher_net, matcher_cfg = load_model(matcher or default_run("matcher"), device, "matcher")
        self.points = dict(region=region_cfg["points"], matcher=matcher_cfg["points"])
        if self.routes:
            _, self.router_net, router_cfg = load_model(router or default_run("router"), device, "router")
            self.points["router"] = router_cfg["points"]
        if not positioning:
            self.name += "-no-positioning"
        if decompose == "vlm":
            self.name += "-vlm"
        if estimator != DEFAULT_ESTIMATOR:
            self.name += f"-{estimator}"
        if not relative_moves:
            self.name += "-no-relative-moves"
        if regions != DEFAULT_REGIONS:
            self.name += f"-{regions}-regions"

    @contextmanager
    def _timed(self, part: str) -> Iterator[None]:
        start = time.perf_counter()
        yield
        self.perception[part] += time.perf_counter() - start

    def _clouds(self, index: torch.Tensor, points: int, masks=None):
        collision = previous_collision(self.demo, index)
        return frame_clouds(self.demo[index], collision, _identity(len(index)), points, self.device, masks)

    def frames(self, demo: Demo) -> Demo:
        """The demo with the decision frames this policy imitates (ManiLong-Shot: all of them, its macro-steps)."""
        return demo

    @torch.no_grad()
    def reset(self, demo: Demo) -> None:
        self.perception = dict.fromkeys(PERCEPTION, 0.0)
        demo = self.frames(demo)
        phases = decompose_vlm(*demo_signals(demo), self.vlm).phases if self.decompose == "vlm" else None
        self.demo = demo_table(demo, phases)
        self.demo_opening = demo.robot["gripper_opening"][[f["step"] for f in demo.decisions], 0]
        """per demo frame, the distance between its fingers (m)"""
        self.carry = carried_by(self.demo) if self.relative_moves else ["region"] * len(self.demo)
        k = len(self.demo)
        self.steps = k
        cur = torch.arange(k - 1)
        post = (self.demo["phase"][cur] == STAGES.index("post-contact")) & self.positioning
        p = self.points["region"]
        with self._timed("region"):
            out = self.region_net(self._clouds(cur, p).points, self._clouds(cur + 1, p).points, post.to(self.device))
            prob = out.probabilities().view(k - 1, p).cpu()
            masks = prob > 0.5
            top = prob.topk(MIN_REGION_POINTS, dim=1).indices
            small = masks.sum(1) < MIN_REGION_POINTS
            masks[small] = masks[small].scatter(1, top[small], True)
            if self.region_source == "contact":
                masks = self.contact_regions(masks)
            registers = self.estimator != "learned"
            self.axes = [
                self.region_axis(i, masks[i]) if registers and self.carry[i] == "region" else None
                for i in range(len(masks))
            ]
            """per frame, the frame (4, 4) of the vertical axis its region is a surface of revolution about, or None"""
            self.held_axes = self.held_object_axes()
        self.regions = masks
        self.destination = self.destinations()
        """per frame whose region the open hand goes to pick, the frame whose region it takes it to (or None)"""
        if self.routes:
            with self._timed("demo-routing"):
                demo_state = robot_state(self.demo["qpos"], self.demo["step"]).to(self.device)
                clouds = self._clouds(torch.arange(k), self.points["router"]).points
                self.route_steps = self.router_net.demo_steps(clouds, demo_state)
        self.decision, self.gripper_open, self.last_collision, self.last_step = 0, True, True, -1
        self.last_registration: RegionRegistration | None = None
        self.hand_turn = HandTurn()
        self.put_down: list[tuple[np.ndarray, np.ndarray]] = []
        """(x, y) of the TCP where the demo's and the live hand let go of what they held, per release so far"""
        self.runner_up: int | None = None
        """the second most probable frame of the last routing (None: ruled out)"""

    def contact_regions(self, masks: torch.Tensor) -> torch.Tensor:
        """The region of every frame carried by its region from the demo's motion (``registration.contact_region``,
        what the hand holds left out where the demo's fingers hold something); a frame where no segment qualifies
        keeps the network's region of ``masks``."""
        masks = masks.clone()
        for k in range(len(masks)):
            if self.carry[k] != "region":
                continue
            xyz = self.demo["xyz"][k, : masks.shape[1]].double().numpy()
            tcp = self.demo["tcp"][k].double().numpy()[:3, 3]
            holds = self.demo["gripper_open"][k] < 0.5 and self.demo_opening[k] >= EMPTY_GRASP_BELOW
            held_at = tcp if holds else None  # a hand closed on nothing pushes what it touches
            contact = interaction_pose(self.demo, self.carry, k)[:3, 3]
            mask = contact_region(xyz, contact, held_at, self.registration)
            if mask.any():
                masks[k] = torch.from_numpy(mask)
        return masks

    def region_axis(self, k: int, mask: torch.Tensor) -> np.ndarray | None:
        """The frame (4, 4; world axes, its origin at the region's mean height) of the vertical axis demo frame
        ``k``'s region is a surface of revolution about (``registration.vertical_axis``: a cup, a jar, a bottle);
        None where it is none."""
        region = self.demo["xyz"][k, : len(mask)].double().numpy()[mask.numpy()]
        axis = vertical_axis(region, self.registration)
        return None if axis is None else yaw_about(0.0, np.zeros(3), np.array([*axis, region[:, 2].mean()]))

    def held_object_axes(self) -> list[np.ndarray | None]:
        """Per frame, where the demo's hand holds an object whose region, when the hand went to grip it, was a
        surface of revolution: the frame (4, 4) of its axis (vertical when gripped) in the demo TCP's frame, which
        the grip keeps; None elsewhere."""
        held, gripped, axes = None, None, []
        for k, axis in enumerate(self.axes):
            if self.demo["gripper_open"][k] > 0.5:
                held = None
                gripped = axis if self.carry[k] == "region" else gripped
            elif held is None and gripped is not None and self.demo_opening[k] >= EMPTY_GRASP_BELOW:
                held, gripped = np.linalg.inv(self.demo["tcp"][k].double().numpy()) @ gripped, None
            axes.append(held)
        return axes

    def route(self, obs: Observation) -> int | None:
        """The demo frame to imitate at this decision (None: the demo is done)."""
        row = observation_row(obs, self.gripper_open, self.points["router"])
        collision = torch.tensor([self.last_collision])
        live_route = frame_clouds(row, collision, _identity(1), self.points["router"], self.device)
        state = robot_state(row["qpos"], torch.tensor([self.decision])).to(self.device)
        logits = self.router_net.score(self.route_steps, live_route.points, state)[0]
        router = (1 - ROUTER_FLOOR) * logits[: self.steps - 1].softmax(-1) + ROUTER_FLOOR / (self.steps - 1)
        scores = router.log() + self.route_prior(obs.gripper_opening)
        ranked = scores.argsort(descending=True)
        self.runner_up = int(ranked[1]) if len(ranked) > 1 and bool(scores[ranked[1]].isfinite()) else None
        return int(ranked[0])

    def route_prior(self, gripper_opening: float) -> torch.Tensor:
        """Log prior over the demo frames routing chooses from (all but the last): ``ORDER_PRIOR`` on the frame
        after the last executed one, the rest shared evenly; frames whose gripper state (open or closed before the
        frame) differs from the live one are ruled out, as an open gripper cannot be carrying anything; a grasp
        that closed on nothing (``missed_grasp``) goes back to the approach of that pick."""
        n = self.steps - 1
        prior = torch.full((n,), math.log((1 - ORDER_PRIOR) / max(n - 1, 1)))
        prior[min(self.last_step + 1, n - 1)] = math.log(ORDER_PRIOR)
        if self.missed_grasp(gripper_opening):
            only = torch.full((n,), -math.inf)
            only[self.approach_before(self.last_step)] = 0.0
            return only
        ruled_out = (self.demo["gripper_open"][:n] > 0.5) != self.gripper_open
        if ruled_out.all():  # a gripper state the demonstration never shows: the order alone
            return prior
        return prior.masked_fill(ruled_out, -math.inf)

    def missed_grasp(self, gripper_opening: float) -> bool:
        """Whether the live hand, commanded closed, holds nothing (``EMPTY_GRASP_BELOW``) where the demo's held
        something after the same frame."""
        if self.gripper_open or gripper_opening >= EMPTY_GRASP_BELOW:
            return False
        return bool(self.demo_opening[min(self.last_step + 1, self.steps - 1)] >= EMPTY_GRASP_BELOW)

    def approach_before(self, k: int) -> int:
        """The demo frame that starts the pick which frame ``k`` belongs to: the last collision-checked motion (the
        approach, planned around the scene) before the frame whose action closes the gripper; 0 when none."""
        closing = [
            j
            for j in range(max(k, 0) + 1)
            if self.demo["gripper_open"][j] > 0.5 and self.demo["action_gripper_open"][j] < 0.5
        ]
        before = closing[-1] if closing else max(k, 0)
        approaches = [j for j in range(before) if bool(self.demo["collision"][j])]
        return approaches[-1] if approaches else 0

    @classmethod
    def factory(cls, options: PolicyOptions) -> Callable[[], Policy]:
        runs = {n: Path(options.checkpoint) / n for n in ("region", "matcher", "router")} if options.checkpoint else {}
        return partial(
            cls,
            **runs,
            positioning=options.positioning,
            decompose=options.decompose,
            estimator=options.estimator,
            relative_moves=options.relative_moves,
            regions=options.regions,
        )

    @torch.no_grad()
    def act(self, obs: Observation, segmentation: Segmentation | None = None) -> Action | None:
        if not isinstance(obs, Observation):
            raise TypeError(f"{self.name} acts on an Observation, got {type(obs).__name__}")
        self.hand_turn.observe(obs.tcp_pose)
        with self._timed("routing"):
            k = self.route(obs)
        if k is None:
            return None
        self.decision += 1
        action = self.imitate(k, obs)
        if self.routes and k == self.last_step and self.runner_up is not None and self.idle(action, obs):
            action = self.imitate(self.runner_up, obs)
        self.follow(action)
        return action

    def imitate(self, k: int, obs: Observation) -> Action:
        """Demo frame ``k``'s action in the live scene."""
        action_k = self.demo["action"][k].double().numpy()
        equivalents: tuple[np.ndarray, ...] = ()
        if self.carry[k] == "region":
            target, equivalents = self.region_pose(k, obs, action_k)
        else:
            demo_tcp = self.demo["tcp"][k].double().numpy()
            target = relative_pose(self.carry[k], obs.tcp_pose, demo_tcp, action_k, self.hand_turn.offset)
        return Action(
            pose=target,
            gripper_open=bool(self.demo["action_gripper_open"][k] > 0.5),
            collision=bool(self.demo["collision"][k]),
            demo_step=k,
            gripper_command=float(self.demo["action_gripper_command"][k]),
            equivalents=equivalents,
        )

    def idle(self, action: Action, obs: Observation) -> bool:
        """Whether ``action`` changes nothing: the TCP already where it goes (``IDLE_REPEAT``), the gripper as
        commanded last."""
        return action.gripper_open == self.gripper_open and poses_near(action.pose, obs.tcp_pose, *IDLE_REPEAT)

    def region_pose(self, k: int, obs: Observation, action_k: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """Demo frame ``k``'s action ``action_k`` carried by its region: where the estimator finds the region in the
        live cloud; and, for a region that is a surface of revolution, the poses turned about its axis
        (``Action.equivalents``), or, while the hand holds an object that is one, turned about the object's."""
        pm = self.points["matcher"]
        collision = torch.tensor([self.last_collision])
        learned = None
        if self.estimator != "registration":
            with self._timed("matching"):
                region = self._clouds(torch.tensor([k]), pm, self.regions[k : k + 1, :pm])
                live = frame_clouds(
                    observation_row(obs, self.gripper_open, pm), collision, _identity(1), pm, self.device
                )
                match = self.matcher_net(region.points, live.points)
            with self._timed("procrustes"):
                pose = match.pose(self.demo["action"][k : k + 1].float().to(self.device))
            target = pose.transform[0].double().cpu().numpy()
            learned = target @ np.linalg.inv(action_k)
        axis = None
        if self.estimator != "learned":
            with self._timed("registration"):
                motion = self.register(k, obs, learned).transform
                if self.axes[k] is not None:
                    motion = self.facing_robot(motion, self.axes[k][:3, 3])
                    axis = motion @ self.axes[k]
                target = motion @ action_k
        target = self.hand_turn.live(target)
        if self.positioning and not self.gripper_open and self.demo["gripper_open"][k] < 0.5:
            with self._timed("registration"):  # the demo's hand turned as the live one is: the offset is a slip
                demo_tcp = self.hand_turn.live(self.demo["tcp"][k].double().numpy())
                offset = grasp_offset(
                    self.demo["xyz"][k].double().numpy(), demo_tcp, obs.xyz, obs.tcp_pose, self.registration
                )
            target = target @ np.linalg.inv(offset)
        if axis is not None:
            return target, turned_about_object(target, np.linalg.inv(target) @ axis, (0, "z"))
        if self.held_axes[k] is not None:  # put down turned about the held object's own axis
            in_hand = np.linalg.inv(self.hand_turn.offset) @ self.held_axes[k]
            return target, turned_about_object(target, in_hand, (0, "z"))
        return target, ()

    def facing_robot(self, motion: np.ndarray, axis: np.ndarray) -> np.ndarray:
        """``motion`` (4, 4) of a region that is a surface of revolution about the vertical through ``axis`` (3,),
        with its turn about that axis, which no registration can see (a partial view sets the one it finds), chosen
        so that the region faces the robot's base as it did in the demo: the demo's grasp, reached as the demo
        reached it. The last registration keeps that motion (the next frame's prior)."""
        live = motion[:3, :3] @ axis + motion[:3, 3]
        base = np.asarray(ROBOT_BASE.p, np.float64)
        bearing = math.atan2(*(live - base)[1::-1]) - math.atan2(*(axis - base)[1::-1])
        motion = yaw_about(bearing, axis, live)
        self.last_registration = replace(self.last_registration, transform=motion)
        return motion

    def register(self, k: int, obs: Observation, learned: np.ndarray | None) -> RegionRegistration:
        """Geometric registration of demo frame ``k``'s predicted region onto the live cloud; ``learned`` (the
        learned matcher's motion, for ``hybrid``) places the search where it puts the region. Where the region is
        not: where the live hand put an object down (``put_down``, however well it fits there) and, when the open
        hand goes to pick the region, where the demo's hand takes it (``occupied``: the stack a cup goes onto is not
        the cup), each unless the demo's region was there."""
        region = self.region_of(k, self.demo["xyz"][k].double().numpy())
        places = None
        if learned is not None:
            pivot = region.mean(0)
            places = [learned[:3, :3] @ pivot + learned[:3, 3]]
        prior = self.last_registration.transform if self.continues(k) and self.last_registration else None
        centroid = region.mean(0)[:2]
        occupied = []
        j = self.destination[k]
        if j is not None:
            pivot = self.region_of(j, self.demo["xyz"][j].double().numpy()).mean(0)
            if self.apart(centroid, pivot[:2]):
                taken_to = self.register_frame(j, obs, None, None, [], self.put_down_apart(pivot[:2])).transform
                occupied.append((taken_to[:3, :3] @ pivot + taken_to[:3, 3])[:2])
        put_down = self.put_down_apart(centroid)
        self.last_registration = self.register_frame(k, obs, places, prior, occupied, put_down)
        return self.last_registration

    def region_of(self, k: int, values: np.ndarray) -> np.ndarray:
        """The rows of demo frame ``k``'s per-point ``values`` (its xyz or rgb) that are in its region."""
        mask = self.regions[k].numpy()
        return values[: len(mask)][mask]

    def put_down_apart(self, centroid: np.ndarray) -> list[np.ndarray]:
        """Where the live hand put an object down, of the put-downs whose demo place is apart from ``centroid`` (x, y:
        a demo region's): what lies there is that object, not the region."""
        return [live for demo, live in self.put_down if self.apart(centroid, demo)]

    def apart(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Whether two (x, y) places are further apart than the registration counts as the same place."""
        return bool(np.linalg.norm(a - b) >= self.registration.occupied)

    def register_frame(
        self,
        k: int,
        obs: Observation,
        places: list[np.ndarray] | None,
        prior: np.ndarray | None,
        occupied: list[np.ndarray],
        put_down: list[np.ndarray],
    ) -> RegionRegistration:
        """``register_region`` of demo frame ``k``'s region onto ``obs``'s cloud."""
        demo_xyz, demo_rgb = self.demo["xyz"][k].double().numpy(), self.demo["rgb"][k].numpy()
        region, region_rgb = self.region_of(k, demo_xyz), self.region_of(k, demo_rgb)
        live_xyz, live_rgb = np.asarray(obs.xyz), np.asarray(obs.rgb)
        return register_region(
            region,
            demo_xyz,
            live_xyz,
            self.registration,
            places,
            region_rgb,
            demo_rgb,
            live_rgb,
            prior,
            occupied,
            put_down,
        )

    def destinations(self) -> list[int | None]:
        """Per demo frame whose region the open hand goes to pick (it is carried by its region): the frame whose
        region the hand then takes it to (the first region-carried frame that holds it); None elsewhere."""
        n, out = len(self.demo), []
        for k in range(n):
            taken, closed = None, False
            for i in range(k + 1, n) if self.carry[k] == "region" and self.demo["gripper_open"][k] > 0.5 else ():
                holds = bool(self.demo["gripper_open"][i] < 0.5 and self.demo_opening[i] >= EMPTY_GRASP_BELOW)
                if closed and not holds:
                    break
                closed = closed or holds
                if holds and self.carry[i] == "region":
                    taken = i
                    break
            out.append(taken)
        return out

    def continues(self, k: int) -> bool:
        """Whether demo frame ``k`` goes on with the interaction of the last executed one: it is the next frame and
        does not start a new interaction (a pre-contact frame after a post-contact one)."""
        if k != self.last_step + 1 or k == 0:
            return False
        pre, post = STAGES.index("pre-contact"), STAGES.index("post-contact")
        return not (int(self.demo["phase"][k]) == pre and int(self.demo["phase"][k - 1]) == post)

    def follow(self, action: Action) -> None:
        """Takes ``action`` as what was executed at this decision: its gripper command and collision flag are the
        next decision's input features (an oracle-driven diagnosis executes other actions than this policy's); where
        it lets go of what the demo's hand held, the place is kept (``put_down``)."""
        k = action.demo_step
        if (
            action.gripper_open
            and not self.gripper_open
            and k is not None
            and self.demo["gripper_open"][k] < 0.5  # the demo's hand closed at k: not the approach after a miss
            and self.demo_opening[k] >= EMPTY_GRASP_BELOW
        ):
            self.put_down.append((self.demo["action"][k, :2, 3].double().numpy(), action.pose[:2, 3].copy()))
        self.gripper_open, self.last_collision = action.gripper_open, action.collision
        self.hand_turn.executed(action)
        if action.demo_step is not None:
            self.last_step = action.demo_step

"""Scripted demonstrations on disk, in ManiSkill's trajectory format plus what the method needs.

One episode is one pair ``episode_<index>.h5`` / ``episode_<index>.json`` in a split folder, written
by ManiSkill's ``RecordEpisode`` (actions, env states: replayable by ``python -m manilong_ms.replay``), with
this package's additions inside the same h5 under ``traj_0/manilong``:

- ``robot/{qpos, qvel, tcp_pose, gripper_opening}``: per control step, T+1 rows (reset included);
  ``robot/gripper_command``: the gripper action of each of the T steps;
- ``variation`` (attribute): the task variation the episode ran (kept by the evaluation layouts of a one-shot demo);
- ``events`` (JSON attribute): the true gripper events ``{step, type: grasp|release, object}``, the state row
  at which the fingers started or stopped holding an object (from contact forces, not from the commands);
- ``decisions/<k>``: the point cloud at decision frame k (before each waypoint, and at the end): ``xyz``
  float16, ``rgb`` uint8, ``seg`` int16 instance ids, attributes ``label``, ``step`` and ``collision`` (whether
  the waypoint's motion was planned with collision checking: the action's collision flag) and ``poses`` (JSON:
  the simulator's pose of every segmented object, name -> x, y, z, qw, qx, qy, qz; for the privileged oracle);
  the id -> (name, class) map is the JSON attribute ``id_map`` of ``decisions``.

Files are written in a temporary folder and moved in place, the ``.json`` last: an episode exists when its
``.json`` does, so an interrupted run leaves nothing half-written and a rerun skips finished episodes.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
from mani_skill.utils.wrappers import RecordEpisode

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.tasks.registry import get_task
from manilong_ms.tasks.solver import run_solver
from manilong_ms.video import FrameRecorder, header, outcome_text

COMPRESSION = dict(compression="gzip", compression_opts=4)
EPISODE_FILE = re.compile(r"episode_(\d{6})\.json")
DEMO_FORMAT = 1
"""version of the ``traj_0/manilong`` group a demo file holds (its attribute ``format``; files without one are 1)"""


class DemoError(RuntimeError):
    """A demonstration file is missing or unreadable; the message names the file and the problem."""


class _KeepOpen(gym.Wrapper):
    """Lets RecordEpisode close its files without closing the env, which is reused for the next episode."""

    def close(self):
        pass


class _RobotStateLog(gym.Wrapper):
    """Logs the robot state after reset and after every step, and the true gripper events: the steps at
    which the fingers start or stop holding an object (contact queries only while the gripper moves)."""

    WATCH_STEPS = 25  # steps after a gripper command change in which holding can start or stop

    def __init__(self, env):
        super().__init__(env)
        self.rows: dict[str, list[np.ndarray]] = {}
        self.commands: list[float] = []
        self.events: list[dict] = []
        self._held: set[str] = set()
        self._watch = 0

    def _log(self):
        agent = self.env.unwrapped.agent
        row = dict(
            qpos=agent.robot.get_qpos()[0],
            qvel=agent.robot.get_qvel()[0],
            tcp_pose=agent.tcp.pose.raw_pose[0],
            gripper_opening=agent.gripper_opening[0:1],
        )
        for k, v in row.items():
            self.rows.setdefault(k, []).append(v.cpu().numpy().astype(np.float32))

    def reset(self, **kwargs):
        self.rows, self.commands, self.events, self._held, self._watch = {}, [], [], set(), 0
        out = self.env.reset(**kwargs)
        self._log()
        return out

    def step(self, action):
        out = self.env.step(action)
        command = float(np.asarray(action).reshape(-1)[-1])
        if self.commands and command != self.commands[-1]:
            self._watch = self.WATCH_STEPS
        self.commands.append(command)
        self._log()
        if self._watch:
            self._watch -= 1
            self._update_events()
        return out

    def _update_events(self) -> None:
        base = self.env.unwrapped
        objects = base.graspable_objects()
        mask = base.agent.grasped(list(objects.values()))[0].tolist()
        held = {name for name, is_held in zip(objects, mask, strict=True) if is_held}
        step = len(self.commands)  # index of the state row just logged
        self.events += [dict(step=step, type="grasp", object=n) for n in sorted(held - self._held)]
        self.events += [dict(step=step, type="release", object=n) for n in sorted(self._held - held)]
        self._held = held


@dataclass
class EpisodeRecord:
    seed: int
    success: bool
    steps: int
    seconds: float
    failure: str = ""
    h5: Path | None = None
    frames: list[dict] = field(default_factory=list)


def make_demo_env(task_id: str, render_video: bool = False, **kwargs) -> gym.Env:
    """The CPU env demonstrations are recorded in: joint-position control, no per-step observations."""
    get_task(task_id)
    return gym.make(
        task_id,
        obs_mode="none",
        control_mode="pd_joint_pos",
        render_mode="rgb_array" if render_video else None,
        **kwargs,
    )


def episode_name(index: int) -> str:
    return f"episode_{index:06d}"


def record_episode(
    env: gym.Env,
    out_dir: Path,
    index: int,
    seed: int,
    options: dict | None = None,
    point_clouds: bool = True,
    video: bool = False,
    planner: MotionPlanner | None = None,
) -> EpisodeRecord:
    """Runs the scripted solver once with ``seed`` (and reset ``options``) and, if it succeeds, writes it as
    episode ``index``."""
    base = env.unwrapped
    out_dir = Path(out_dir)
    name = episode_name(index)
    tmp = out_dir / f".tmp_{name}"
    shutil.rmtree(tmp, ignore_errors=True)
    frames_env = FrameRecorder(env) if video else None
    rec = RecordEpisode(
        _KeepOpen(frames_env or env),
        str(tmp),
        trajectory_name=name,
        save_video=False,
        source_type="motionplanning",
        source_desc=f"manilong-ms scripted solver for {base.task_id}",
        video_fps=20,
    )
    log = _RobotStateLog(rec)
    frames: list[dict] = []

    def on_decision(label: str, collision: bool) -> None:
        if frames_env is not None:
            frames_env.decision += 1
        if point_clouds:
            pc = base.capture_point_cloud()
            frames.append(
                dict(
                    label=label,
                    step=len(log.commands),
                    collision=collision,
                    xyz=pc.xyz[0].cpu().numpy(),
                    rgb=pc.rgb[0].cpu().numpy(),
                    seg=pc.seg[0].cpu().numpy(),
                    id_map=pc.id_map,
                    poses=base.segment_poses(),
                )
            )
        else:
            frames.append(dict(label=label, step=len(log.commands), collision=collision))

    outcome = run_solver(log, seed, options=options, on_decision=on_decision, planner=planner)
    rec.close()
    record = EpisodeRecord(seed, outcome.success, outcome.steps, outcome.seconds, outcome.failure, frames=frames)
    if not outcome.success:
        shutil.rmtree(tmp, ignore_errors=True)
        return record
    h5_path = tmp / f"{name}.h5"
    with h5py.File(h5_path, "a") as f:
        grp = f["traj_0"].create_group("manilong")
        robot = grp.create_group("robot")
        for k, rows in log.rows.items():
            robot.create_dataset(k, data=np.stack(rows), **COMPRESSION)
        robot.create_dataset("gripper_command", data=np.asarray(log.commands, dtype=np.float32), **COMPRESSION)
        grp.attrs["events"] = json.dumps(log.events)
        grp.attrs["variation"] = int(base.variation[0])
        grp.attrs["format"] = DEMO_FORMAT
        dec = grp.create_group("decisions")
        for k, fr in enumerate(frames):
            g = dec.create_group(str(k))
            g.attrs["label"], g.attrs["step"], g.attrs["collision"] = fr["label"], fr["step"], fr["collision"]
            if point_clouds:
                g.create_dataset("xyz", data=fr["xyz"].astype(np.float16), **COMPRESSION)
                g.create_dataset("rgb", data=fr["rgb"], **COMPRESSION)
                g.create_dataset("seg", data=fr["seg"].astype(np.int16), **COMPRESSION)
                g.attrs["poses"] = json.dumps({name: pose.tolist() for name, pose in fr["poses"].items()})
        if point_clouds and frames:
            dec.attrs["id_map"] = json.dumps({str(i): list(v) for i, v in frames[0]["id_map"].items()})
    out_dir.mkdir(parents=True, exist_ok=True)
    if frames_env is not None:
        title = header(base.task_id, int(base.variation[0]), "scripted demonstration", seed)
        frames_env.save(out_dir / f"{name}.mp4", title, outcome_text(True, len(frames), 0), True)
    (tmp / h5_path.name).replace(out_dir / h5_path.name)
    (tmp / f"{name}.json").replace(out_dir / f"{name}.json")
    shutil.rmtree(tmp, ignore_errors=True)
    record.h5 = out_dir / h5_path.name
    return record


def finished_episodes(out_dir: Path) -> set[int]:
    """Indices of the complete episodes in ``out_dir`` (those whose .json, written last, exists)."""
    found = (EPISODE_FILE.fullmatch(p.name) for p in Path(out_dir).glob("episode_*.json"))
    return {int(m.group(1)) for m in found if m and (Path(out_dir) / f"{episode_name(int(m.group(1)))}.h5").exists()}


@dataclass
class Demo:
    """One recorded demonstration, loaded."""

    task_id: str
    seed: int
    actions: np.ndarray
    robot: dict[str, np.ndarray]
    decisions: list[dict]
    id_map: dict[int, tuple[str, str]]
    events: list[dict]
    reset_options: dict = field(default_factory=dict)
    """the options that reproduce the episode's task variation on any layout seed"""


def load_demo(h5_path: Path) -> Demo:
    """Reads an episode written by ``record_episode``; raises DemoError naming the file and what is wrong."""
    h5_path = Path(h5_path)
    json_path = h5_path.with_suffix(".json")
    for p in (h5_path, json_path):
        if not p.exists():
            raise DemoError(f"demo file not found: {p}")
    try:
        meta = json.loads(json_path.read_text())
        with h5py.File(h5_path, "r") as f:
            traj = f["traj_0"]
            ml = traj["manilong"]
            version = int(ml.attrs.get("format", 1))
            if version != DEMO_FORMAT:
                raise DemoError(
                    f"demo file {h5_path} has format version {version}; this manilong-ms reads version "
                    f"{DEMO_FORMAT}: regenerate it with manilong generate"
                )
            robot = {k: ml["robot"][k][()] for k in ml["robot"]}
            dec = ml["decisions"]
            id_map = {int(k): tuple(v) for k, v in json.loads(dec.attrs.get("id_map", "{}")).items()}
            decisions = []
            for k in sorted(dec, key=int):
                g = dec[k]
                if "collision" not in g.attrs:
                    raise DemoError(f"demo file {h5_path} lacks the attribute 'collision' of decision frame {k}")
                frame = dict(label=str(g.attrs["label"]), step=int(g.attrs["step"]))
                frame["collision"] = bool(g.attrs["collision"])
                if "poses" in g.attrs:
                    frame["poses"] = {n: np.asarray(p) for n, p in json.loads(g.attrs["poses"]).items()}
                frame.update({name: g[name][()] for name in ("xyz", "rgb", "seg") if name in g})
                decisions.append(frame)
            actions = traj["actions"][()]
            events = json.loads(ml.attrs["events"])
            variation = int(ml.attrs["variation"]) if "variation" in ml.attrs else None
    except KeyError as err:
        found = re.search(r"object '([^']+)'", str(err.args[0]))  # h5py wraps the missing name in a message
        field = found.group(1) if found else err.args[0]
        raise DemoError(f"demo file {h5_path} lacks the field {field!r} (not written by manilong generate?)") from err
    except (OSError, ValueError) as err:
        raise DemoError(f"corrupt demo file {h5_path}: {err}") from err
    episode = meta["episodes"][0]
    options = dict(episode.get("reset_kwargs", {}).get("options", {}))
    if variation is not None:  # sampled from the seed when not given: evaluation layouts keep it
        options["variation"] = variation
    return Demo(
        meta["env_info"]["env_id"], int(episode["episode_seed"]), actions, robot, decisions, id_map, events, options
    )

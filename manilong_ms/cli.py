"""The ``manilong`` command line: ``tasks``, ``solve``, ``generate``, ``demo``, ``bench sim``, ``bench gpu``."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Annotated

import tyro
from tqdm import tqdm

from manilong_ms.eval.bench import GpuBench, SimBench


def _tasks():
    import manilong_ms.tasks as tasks

    return tasks


def tasks(json_out: Annotated[bool, tyro.conf.arg(name="json")] = False) -> None:
    """List every registered task with its level, number of interactions and variations."""
    rows = [asdict(cls.info()) for _, cls in sorted(_tasks().TASKS.items())]
    if json_out:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'task':34s} {'level':6s} {'interactions':>12s} {'variations':>10s}")
    for r in rows:
        print(f"{r['task_id']:34s} {r['level']:6s} {r['num_interactions']:12d} {r['num_variations']:10d}")


def solve(
    task: str, episodes: int = 10, seed: int = 0, json_out: Annotated[bool, tyro.conf.arg(name="json")] = False
) -> None:
    """Run the scripted solver of TASK on seeds SEED..SEED+EPISODES-1 and report its success rate."""
    from manilong_ms.agents.planner import MotionPlanner
    from manilong_ms.demos import make_demo_env
    from manilong_ms.tasks.solver import run_solver

    env = make_demo_env(task)
    env.reset(seed=seed)
    planner = MotionPlanner.for_env(env)
    results = []
    for s in tqdm(range(seed, seed + episodes), desc=f"solve {task}", file=sys.stderr):
        out = run_solver(env, s, planner=planner)
        results.append(dict(seed=s, success=out.success, seconds=out.seconds, steps=out.steps, failure=out.failure))
    env.close()
    n_ok = sum(r["success"] for r in results)
    report = dict(
        task=task,
        episodes=episodes,
        seed=seed,
        successes=n_ok,
        success_rate=n_ok / max(episodes, 1),
        seconds_per_episode=sum(r["seconds"] for r in results) / max(episodes, 1),
        failures=[r for r in results if not r["success"]],
    )
    if json_out:
        print(json.dumps(report))
    else:
        print(
            f"{task}: {n_ok}/{episodes} solved ({report['success_rate']:.0%}), "
            f"{report['seconds_per_episode']:.2f} s per episode"
        )


def generate(
    task: str,
    num_demos: int = 10,
    out: Path = Path("demos"),
    seed: int = 0,
    point_clouds: bool = True,
    video: bool = False,
    max_seeds: int | None = None,
) -> None:
    """Record NUM_DEMOS successful scripted demonstrations of TASK into OUT/TASK/ (resumable).

    Seeds SEED, SEED+1, ... are tried in order; a seed the solver fails is noted in failed_seeds.json and
    skipped, so a rerun of the same command continues where the last one stopped."""
    from manilong_ms.agents.planner import MotionPlanner
    from manilong_ms.cache import atomic_write_text
    from manilong_ms.demos import finished_seeds, make_demo_env, record_episode

    out_dir = Path(out) / task
    out_dir.mkdir(parents=True, exist_ok=True)
    failed_path = out_dir / "failed_seeds.json"
    failed = set(json.loads(failed_path.read_text())) if failed_path.exists() else set()
    done = finished_seeds(out_dir)
    limit = max_seeds if max_seeds is not None else 3 * num_demos + 10
    env = make_demo_env(task, render_video=video)
    env.reset(seed=seed)
    planner = MotionPlanner.for_env(env)
    bar = tqdm(total=num_demos, initial=min(len(done), num_demos), desc=f"generate {task}", file=sys.stderr)
    s = seed
    while len(done) < num_demos and s < seed + limit:
        if s not in done and s not in failed:
            rec = record_episode(env, out_dir, s, point_clouds=point_clouds, video=video, planner=planner)
            if rec.success:
                done.add(s)
                bar.update(1)
            else:
                failed.add(s)
                atomic_write_text(failed_path, json.dumps(sorted(failed)))
                tqdm.write(f"seed {s}: solver failed ({rec.failure or 'goal not reached'}), skipped", file=sys.stderr)
        s += 1
    bar.close()
    env.close()
    print(json.dumps(dict(task=task, out=str(out_dir), demos=len(done), failed_seeds=sorted(failed))))
    if len(done) < num_demos:
        raise SystemExit(f"only {len(done)} of {num_demos} demos after trying {limit} seeds")


def demo(out: Path = Path("demo_out"), task: str = "ManiLong-StackBlocks-v1", seed: int = 0) -> None:
    """The quick-start job: one demonstration, its video and a picture of its first fused point cloud."""
    from manilong_ms.demos import episode_name, load_demo
    from manilong_ms.visualize import plot_point_cloud

    generate(task, num_demos=1, out=out, seed=seed, video=True)
    out_dir = Path(out) / task
    h5 = sorted(out_dir.glob("episode_*.h5"))[0]
    d = load_demo(h5)
    first = d.decisions[0]
    png = plot_point_cloud(
        first["xyz"],
        first["seg"],
        d.id_map,
        out_dir / f"{episode_name(d.seed)}_pointcloud.png",
        title=f"{task} seed {d.seed}: first decision frame ({len(first['xyz'])} points)",
    )
    mp4 = out_dir / f"{episode_name(d.seed)}.mp4"
    print(f"demonstration: {h5}\nvideo: {mp4 if mp4.exists() else '(not written)'}\npoint cloud: {png}")


def bench(
    cmd: Annotated[
        Annotated[SimBench, tyro.conf.subcommand("sim")] | Annotated[GpuBench, tyro.conf.subcommand("gpu")],
        tyro.conf.OmitSubcommandPrefixes,
        tyro.conf.arg(name=""),
    ],
) -> None:
    """Benchmarks: ``sim`` (CPU or GPU, against ManiSkill's PickCube-v1) and ``gpu`` (physx_cuda batching)."""
    cmd.run()


def main() -> None:
    from manilong_ms.demos import DemoError
    from manilong_ms.tasks.registry import UnknownTaskError

    try:
        tyro.extras.subcommand_cli_from_dict(
            dict(tasks=tasks, solve=solve, generate=generate, demo=demo, bench=bench), prog="manilong"
        )
    except (UnknownTaskError, DemoError) as err:
        print(f"manilong: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None

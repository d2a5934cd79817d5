"""The 'manilong' command line: one function per subcommand, its arguments checked before it runs
('manilong_ms.usage'); a bad argument is one line 'manilong: error: ...' with exit code 2 and nothing written.
'--debug' (or 'MANILONG_DEBUG=1') shows the traceback instead."""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
import tyro
from tqdm import tqdm

from manilong_ms.agents.planner import MotionPlanner
from manilong_ms.checkpoint import CheckpointError, load_model
from manilong_ms.datasets import (
    TRAIN_DEMOS,
    VARIATIONS,
    Job,
    Plan,
    check_dataset,
    evaluated_tasks,
    missing_manifest,
    suite_plan,
)
from manilong_ms.datasets import generate as generate_dataset
from manilong_ms.decompose import PhaseError, boundary_scores, decompose_rules
from manilong_ms.demos import DemoError, episode_name, load_demo, make_demo_env
from manilong_ms.eval.bench import GenerateBench, GpuBench, SimBench
from manilong_ms.eval.config import EvalConfig, Suite
from manilong_ms.eval.diagnose import diagnose as run_diagnosis
from manilong_ms.eval.diagnose import render_diagnosis
from manilong_ms.eval.eval_bench import EvalBench
from manilong_ms.eval.evaluate import evaluate_policy
from manilong_ms.eval.expected import expectation
from manilong_ms.eval.model_bench import ModelsBench
from manilong_ms.eval.protocol import Protocol
from manilong_ms.eval.report import ReportError, render
from manilong_ms.eval.run_folder import RunFolderError, one_shot_demos
from manilong_ms.frames import demo_signals
from manilong_ms.labels import LabelError, label_pair
from manilong_ms.policy import (
    DEFAULT_ESTIMATOR,
    DEFAULT_REGIONS,
    Estimator,
    PolicyOptions,
    RegionSource,
    policy_factory,
)
from manilong_ms.ranks import Ranks
from manilong_ms.tasks.registry import TASKS, UnknownTaskError, get_task
from manilong_ms.tasks.solver import run_solver
from manilong_ms.train.config import NETWORKS, TrainConfig
from manilong_ms.train.data import VALIDATION_EVERY, TrainingDataError, build_training_data
from manilong_ms.train.trainer import TrainingError, objective_for
from manilong_ms.train.trainer import evaluate as evaluate_network
from manilong_ms.train.trainer import train as run_training
from manilong_ms.usage import AtLeast, Exists, Output, Task, UsageError, checked, one_line_parse_errors
from manilong_ms.visualize import plot_label_pair, plot_point_cloud, plot_timeline
from manilong_ms.vlm import VLMConfig, VLMError, decompose_vlm

JsonFlag = Annotated[bool, tyro.conf.arg(name="json")]


def _chosen_tasks(tasks: list[str] | None, suite: str | None) -> list[str]:
    chosen = list(tasks or []) + (evaluated_tasks(suite) if suite else [])
    if not chosen:
        raise UsageError("give --tasks ID [ID ...] or --suite NAME")
    return chosen


@checked
def tasks(json_out: JsonFlag = False) -> None:
    """List every registered task with its level, number of interactions, variations, the RLBench task it
    rebuilds and the paper's success (%) of each model on it.

    Args:
        json_out: print the list as JSON.
    """
    rows = [asdict(cls.info()) for _, cls in sorted(TASKS.items())]
    if json_out:
        print(json.dumps(rows, indent=2))
        return
    width = {m: max(len(m), 5) for m in (rows[0]["paper"] if rows else {})}
    header = " ".join(f"{m:>{w}}" for m, w in width.items())
    print(f"{'task':40s} {'level':6s} {'interactions':>12s} {'variations':>10s}  paper: {header}")
    for r in rows:
        cells = (f"{r['paper'][m]:>{w}.1f}" if m in r["paper"] else f"{'-':>{w}}" for m, w in width.items())
        paper = "       " + " ".join(cells)
        print(f"{r['task_id']:40s} {r['level']:6s} {r['num_interactions']:12d} {r['num_variations']:10d}  {paper}")


@checked
def solve(
    task: Annotated[str, Task()],
    episodes: Annotated[int, AtLeast(1)] = 10,
    seed: Annotated[int, AtLeast(0)] = 0,
    json_out: JsonFlag = False,
) -> None:
    """Run a task's scripted solver on consecutive seeds and report its success rate.

    Args:
        task: task id (see 'manilong tasks').
        episodes: number of episodes, one per seed.
        seed: the first seed; the episodes use SEED .. SEED+EPISODES-1.
        json_out: print the report as JSON (success_rate, seconds_per_episode, failures).
    """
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
        success_rate=n_ok / episodes,
        seconds_per_episode=sum(r["seconds"] for r in results) / episodes,
        failures=[r for r in results if not r["success"]],
    )
    if json_out:
        print(json.dumps(report))
    else:
        print(
            f"{task}: {n_ok}/{episodes} solved ({report['success_rate']:.0%}), "
            f"{report['seconds_per_episode']:.2f} s per episode"
        )


@checked
def generate(
    task: Annotated[str | None, Task()] = None,
    suite: Suite | None = None,
    num_demos: Annotated[int | None, AtLeast(1)] = None,
    split: Literal["train", "oneshot", "variations"] = "train",
    out: Annotated[Path, Output()] = Path("demos"),
    workers: Annotated[int, AtLeast(1)] = 1,
    point_clouds: bool = True,
    video: bool = False,
    all_variations: bool = False,
) -> None:
    """Record scripted demonstrations into a dataset folder, with OUT/manifest.json; resumable (finished episodes
    are skipped, so rerunning the same command continues an interrupted one). Episode k always uses the same seed.

    Args:
        task: the task to record (give this or --suite).
        suite: 100 training demos of each short-horizon task of the suite and one one-shot demo (with the
            evaluation seeds) of each task it evaluates; 'slice' (the vertical slice) evaluates only its long-horizon
            tasks; 'sh', 'lh', 'lh-1', 'lh-2', 'lh-3' by level; 'all'.
        num_demos: episodes to record (default: 10 of train, 1 of oneshot, one per variation of variations); for a
            suite, the training demos of each of its short-horizon tasks (default 100).
        split: 'train' (training demos), 'oneshot' (the demonstration evaluations imitate) or 'variations'
            (episode k shows variation k).
        out: dataset folder; episodes go to OUT/<task>/<split>/episode_<k>.h5|.json.
        workers: parallel recording processes.
        point_clouds: store the fused point cloud of every decision frame (policies and training need them).
        video: also write an mp4 of each episode.
        all_variations: with --suite, also one demo of every variation of each task it evaluates (the variations
            split, what 'manilong eval --all-variations' imitates).
    """
    if (task is None) == (suite is None):
        raise UsageError("give exactly one of --task or --suite")
    if suite is not None:
        if split != "train":
            raise UsageError(f"--split {split}: a suite records its own splits; give --task to record one split")
        train = TRAIN_DEMOS if num_demos is None else num_demos
        plan = suite_plan(suite, train_demos=train, all_variations=all_variations)
    else:
        if all_variations:
            raise UsageError("--all-variations goes with --suite; give --task ID --split variations for one task")
        variations = get_task(task).info().num_variations
        count = num_demos if num_demos is not None else {"train": 10, "oneshot": 1, VARIATIONS: variations}[split]
        if split == VARIATIONS and count > variations:
            raise UsageError(f"--num-demos: {task} has {variations} variations, not {count}")
        plan = Plan([Job(task, split, count)])
    manifest = generate_dataset(plan, out, workers=workers, point_clouds=point_clouds, video=video)
    if not Ranks.from_env().main:  # under torchrun rank 0 speaks for the run
        return
    print(
        json.dumps(
            dict(
                out=str(out),
                episodes=manifest["num_episodes"],
                total_bytes=manifest["total_bytes"],
                generation_seconds=round(manifest["generation_seconds"], 1),
            )
        )
    )


@checked
def decompose(
    demo: Annotated[list[Path], tyro.conf.UseAppendAction, Exists()],
    method: Literal["rules", "vlm"] = "rules",
    json_out: JsonFlag = False,
    tolerance: Annotated[int, AtLeast(0)] = 2,
    plot: Annotated[Path | None, Output("file")] = None,
    vlm_fallback: bool = False,
) -> None:
    """Split demonstrations into pre-contact / grasping / post-contact phases and score the interaction
    boundaries against the true gripper events recorded during generation.

    Args:
        demo: an episode .h5 file or a folder of them (repeat --demo for more).
        method: 'rules' (gripper state and joint velocity) or 'vlm' (an OpenAI-compatible chat endpoint:
            MANILONG_VLM_BASE_URL, MANILONG_VLM_MODEL, OPENAI_API_KEY).
        json_out: print every demo's phases and scores as JSON.
        tolerance: frames a predicted boundary may be off a true event and still count.
        plot: write a timeline PNG of the first demo here.
        vlm_fallback: when the VLM gives no valid answer, fall back to the rules instead of failing.
    """
    files = [f for d in demo for f in (sorted(d.rglob("episode_??????.h5")) if d.is_dir() else [d])]
    if not files:
        raise DemoError(f"--demo: no demonstration files in {', '.join(map(str, demo))}")
    records, hits, n_pred, n_true = [], 0, 0, 0
    for f in files:
        d = load_demo(f)
        signals = demo_signals(d)
        result = (
            decompose_rules(*signals)
            if method == "rules"
            else decompose_vlm(*signals, VLMConfig(fallback=vlm_fallback))
        )
        scores = boundary_scores(result.events, d.events, tolerance)
        hits, n_pred, n_true = hits + scores["matched"], n_pred + scores["predicted"], n_true + scores["true"]
        records.append(
            dict(
                demo=str(f),
                task=d.task_id,
                num_phases=len(result.phases),
                cycles=sum(p.stage == "post-contact" for p in result.phases),
                scores=scores,
                true_events=d.events,
                **result.as_dict(),
            )
        )
        if plot is not None and len(records) == 1:
            plot_timeline(
                signals[1],
                np.linalg.norm(signals[2], axis=-1),
                result.phases,
                d.events,
                plot,
                title=f"{f.name} ({d.task_id}, {result.method}): P {scores['precision']:.2f} "
                f"R {scores['recall']:.2f} at {tolerance} frames",
            )
    total = dict(
        demos=len(files),
        tolerance=tolerance,
        precision=hits / n_pred if n_pred else 1.0,
        recall=hits / n_true if n_true else 1.0,
    )
    if json_out:
        print(json.dumps(dict(method=method, aggregate=total, demos=records)))
        return
    for r in records:
        print(
            f"{r['demo']}: {r['num_phases']} phases ({r['cycles']} cycles), "
            f"precision {r['scores']['precision']:.2f} recall {r['scores']['recall']:.2f}  [{r['method']}]"
        )
    print(
        f"all {total['demos']} demos: precision {total['precision']:.3f} recall {total['recall']:.3f} "
        f"at a {tolerance}-frame tolerance"
    )


@checked
def labels(
    demo: Annotated[list[Path], tyro.conf.UseAppendAction, Exists("file")],
    step: Annotated[int, AtLeast(0)],
    radius: Annotated[float, AtLeast(0.001)] = 0.05,
    plot: Annotated[Path | None, Output("file")] = None,
    json_out: JsonFlag = False,
) -> None:
    """Ground-truth invariant region and correspondences of one decision frame of two demos of one task.

    Args:
        demo: the two episode .h5 files ('--demo A --demo B').
        step: the decision frame (0-based; point clouds exist at decision frames only).
        radius: correspondences are mutual nearest neighbours within this distance (m) in the action-pose frame.
        plot: write both clouds with the region and a sample of correspondences to this PNG.
        json_out: print the labels as JSON.
    """
    if len(demo) != 2:
        raise UsageError(f"--demo: give exactly two demos (--demo A --demo B), got {len(demo)}")
    a, b = load_demo(demo[0]), load_demo(demo[1])
    frames = min(len(a.decisions), len(b.decisions))
    if step >= frames:
        raise UsageError(f"--step: the demos have {frames} decision frames (0..{frames - 1}), not {step}")
    lab = label_pair(a, b, step, radius)
    report = dict(
        step=step,
        decision=lab.label,
        region_a=lab.region_a,
        region_b=lab.region_b,
        displacement=lab.displacement,
        correspondences=len(lab.pairs),
        candidates=lab.candidates,
    )
    if plot is not None:
        plot_label_pair(
            a.decisions[step]["xyz"],
            b.decisions[step]["xyz"],
            lab,
            plot,
            title=f"{a.task_id} frame {step} ({lab.label}): region {lab.region_a} / {lab.region_b}, "
            f"mean displacement {lab.displacement * 1000:.1f} mm, {len(lab.pairs)} correspondences",
        )
    print(json.dumps(report) if json_out else "\n".join(f"{k}: {v}" for k, v in report.items()))


DEMO_POLICIES = ("manilong", "replay", "oracle")
DEMO_TASK = "ManiLong-TakeItemOutOfDrawer-v1"


@checked
def demo(
    out: Annotated[Path, Output()] = Path("demo_out"),
    task: Annotated[str, Task()] = DEMO_TASK,
    trials: Annotated[int, AtLeast(1)] = 3,
    workers: Annotated[int, AtLeast(0)] = 0,
) -> None:
    """The main job, offline: one demonstration of an unseen long-horizon task (recorded once, reused on rerun),
    then ManiLong-Shot (the committed tiny checkpoints), the replay baseline and the privileged oracle imitate it
    on new layouts; a report, videos, and per policy what was expected against what happened.

    Args:
        out: output folder (the demonstration in OUT/<task>/oneshot, the evaluations and report in OUT/eval).
        task: the task to imitate.
        trials: new layouts per policy.
        workers: evaluation worker processes (0: this process, which reuses the env that recorded the
            demonstration: for a few episodes faster than starting workers).
    """
    generate(task, num_demos=1, split="oneshot", out=out, video=True)
    split_dir = Path(out) / task / "oneshot"
    h5 = split_dir / f"{episode_name(0)}.h5"
    png = split_dir / f"{episode_name(0)}_pointcloud.png"
    if not png.exists():
        d = load_demo(h5)
        first = d.decisions[0]
        title = f"{task} seed {d.seed}: first decision frame ({len(first['xyz'])} points)"
        plot_point_cloud(first["xyz"], first["seg"], d.id_map, png, title=title)
    mp4 = split_dir / f"{episode_name(0)}.mp4"
    print(f"demonstration: {h5}\nvideo: {mp4 if mp4.exists() else '(not written)'}\npoint cloud: {png}")
    runs = [Path(out) / "eval" / policy for policy in DEMO_POLICIES]
    for policy, run in zip(DEMO_POLICIES, runs, strict=True):
        evaluate(EvalConfig(policy, run, Path(out), tasks=[task], seeds=1, trials=trials, workers=workers, videos=1))
    render(runs, Path(out) / "eval")
    print(f"\nWhat to expect against what happened ({task}, {trials} new layouts):")
    for policy, run in zip(DEMO_POLICIES, runs, strict=True):
        row = json.loads((run / "results.json").read_text())["tasks"][task]
        got = round(row["success_mean"] * row["episodes"])
        print(f"  {policy:9s} expected {expectation(policy, task)}; got {got}/{row['episodes']}")
    videos = [str(v) for r in runs for v in sorted((r / "videos").glob("*.mp4"))]
    print(f"report: {Path(out) / 'eval' / 'report.md'}\nvideos: {', '.join(videos)}")


@checked
def dataset(
    action: tyro.conf.Positional[Literal["check"]],
    path: tyro.conf.Positional[Annotated[Path, Exists("dir")]],
    replay_states: bool = True,
) -> None:
    """Dataset tools. 'check DIR': validate a dataset folder against its manifest (every episode readable, sizes
    and checksums, point clouds present, splits disjoint, and each episode's seed reproducing its recorded initial
    state); prints every problem and exits 1 if there is any.

    Args:
        action: 'check'.
        path: the dataset folder (made by 'manilong generate').
        replay_states: also reset each episode's task with its seed and compare the initial state.
    """
    if problem := missing_manifest(path):
        raise UsageError(f"PATH: {problem}")
    problems = check_dataset(path, replay_states=replay_states)
    for line in problems:
        print(f"PROBLEM {line}")
    print(json.dumps(dict(dataset=str(path), ok=not problems, problems=len(problems))))
    if problems:
        raise SystemExit(1)


@checked
def bench(
    cmd: Annotated[
        Annotated[SimBench, tyro.conf.subcommand("sim")]
        | Annotated[GpuBench, tyro.conf.subcommand("gpu")]
        | Annotated[GenerateBench, tyro.conf.subcommand("generate")]
        | Annotated[ModelsBench, tyro.conf.subcommand("models")]
        | Annotated[EvalBench, tyro.conf.subcommand("eval")],
        tyro.conf.OmitSubcommandPrefixes,
        tyro.conf.arg(name=""),
    ],
) -> None:
    """Benchmarks, as ratios to a reference measured in the same run: 'sim' (against ManiSkill's PickCube-v1),
    'gpu' (physx_cuda batching), 'generate' (demos per minute), 'models' (network sizes and speeds, kernels
    against naive references), 'eval' (where evaluation time goes)."""
    cmd.run()


@checked
def train(
    network: Annotated[Literal["region", "matcher", "router", "all"], tyro.conf.Positional],
    cfg: Annotated[TrainConfig, tyro.conf.arg(name="")],
) -> None:
    """Train a network on the short-horizon train split of a dataset (the training tables are built on first use
    into DATA/training); rerunning the same command resumes from OUT/last.pt. Config overrides like
    --optim.lr 3e-4; --config tiny|paper sets the backbone size.

    Args:
        network: 'region', 'matcher', 'router', or 'all' (the three in sequence into OUT/<network>).
    """
    if problem := missing_manifest(cfg.data):
        raise UsageError(f"--data: {problem}")
    device = cfg.device.split(":")[0]
    if device not in ("auto", "cpu", "cuda"):
        raise UsageError(f"--device: {cfg.device!r} is not auto, cpu, cuda or cuda:N")
    if device == "cuda" and not torch.cuda.is_available():
        raise UsageError(f"--device {cfg.device}: no CUDA device on this machine (use --device cpu or auto)")
    networks = NETWORKS if network == "all" else (network,)
    for name in networks:
        out = cfg.out / name if network == "all" else cfg.out
        record = run_training(dataclasses.replace(cfg, network=name, out=out))
        if record:
            print(json.dumps(record))


@checked
def validate(
    run: Annotated[Path, Exists("dir")],
    data: Annotated[Path, Exists("dir")],
    json_out: JsonFlag = False,
    batch_size: Annotated[int | None, AtLeast(1)] = None,
) -> None:
    """Recompute the validation metrics of trained networks on a dataset's held-out demos, next to the metrics
    recorded in their run folders.

    Args:
        run: a run folder, or a folder of them as written by 'train all'.
        data: the dataset the networks were trained on.
        json_out: print the metrics as JSON.
        batch_size: default: the run's (the backbone voxelizes each batch on one grid, so batches of another size
            can change the last digits).
    """
    runs = [run] if (run / "config.json").exists() else [run / n for n in NETWORKS if (run / n).exists()]
    if not runs:
        raise CheckpointError(f"--run: {run} is not a run folder (no config.json) and holds none")
    report = []
    for r in runs:
        network, model, config = load_model(r)
        # runs from before the hold-out was configurable used the default
        table = build_training_data(data, validation_every=config.get("validation_every", VALIDATION_EVERY))
        cfg = dataclasses.replace(TrainConfig(data=data, out=r), network=network, points=config["points"])
        cfg = dataclasses.replace(cfg, **{network: type(getattr(cfg, network))(**config[network])})
        size = batch_size or config["batch_size"]
        metrics = evaluate_network(objective_for(cfg), model, table, table.split(True), torch.device("cpu"), size)
        recorded_path = r / "metrics.json"
        recorded = json.loads(recorded_path.read_text())["validation"] if recorded_path.exists() else None
        report.append(
            dict(
                run=str(r),
                network=network,
                validation=metrics,
                recorded=recorded,
                matches_recorded=recorded is not None
                and all(abs(recorded[k] - v) <= 1e-6 * max(1.0, abs(v)) for k, v in metrics.items()),
            )
        )
    if json_out:
        print(json.dumps(report, indent=2))
    else:
        for row in report:
            values = "  ".join(f"{k} {v:.4g}" for k, v in row["validation"].items())
            print(f"{row['network']:8s} {values}  (recorded: {'same' if row['matches_recorded'] else 'differs'})")


@checked
def evaluate(cfg: Annotated[EvalConfig, tyro.conf.arg(name="")]) -> None:
    """One-shot evaluation: each task imitates its one demonstration DATA/<task>/oneshot/episode_000000.h5 on new
    layouts. Writes OUT/results.json, OUT/episodes.jsonl, OUT/videos/*.mp4, OUT/run.json (the arguments) and a
    wandb run; rerunning the same command skips finished episodes (an OUT holding another run's episodes is
    refused)."""
    chosen = _chosen_tasks(cfg.tasks, cfg.suite)
    if cfg.num_envs > 0 and cfg.backend == "cuda" and not torch.cuda.is_available():
        raise UsageError("--backend cuda: no CUDA device on this machine (use --backend cpu or auto)")
    demos = {task: one_shot_demos(cfg.data, task, cfg.all_variations) for task in chosen}
    results = evaluate_policy(cfg.eval_run(demos))
    if not Ranks.from_env().main:  # under torchrun rank 0 speaks for the run
        return
    for task, row in results["tasks"].items():
        print(
            f"{task:34s} success {row['success_mean']:.2f} ± {row['success_std']:.2f} over {row['episodes']} episodes"
        )
    print(json.dumps(dict(out=str(cfg.out), summary=results["summary"])))


@checked
def diagnose(
    out: Annotated[Path, Output()],
    data: Annotated[Path, Exists("dir")],
    policy: Literal["manilong", "imop"] = "manilong",
    tasks: Annotated[list[str] | None, Task()] = None,
    suite: Suite | None = None,
    seeds: Annotated[int, AtLeast(1)] = 1,
    trials: Annotated[int, AtLeast(1)] = 10,
    budget: Annotated[int, AtLeast(0)] = 0,
    checkpoint: Annotated[Path | None, Exists("dir")] = None,
    positioning: bool = True,
    matcher: Estimator = DEFAULT_ESTIMATOR,
    relative_moves: bool = True,
    regions: RegionSource = DEFAULT_REGIONS,
    true_regions: bool = False,
    workers: Annotated[int, AtLeast(0)] = 1,
) -> None:
    """Where a learned policy's perception loses: the privileged oracle drives each evaluation episode (the layouts
    of 'eval'), the policy acts beside it on the same observations (never executed), and per decision its demo
    step and pose are compared with the oracle's. Writes OUT/diagnosis.json, OUT/diagnosis.md (printed),
    OUT/diagnosis.png and OUT/episodes.jsonl; resumable.

    Args:
        out: diagnosis folder.
        data: dataset folder holding the one-shot demonstrations.
        policy: the learned policy to diagnose.
        tasks: task ids (and/or --suite).
        suite: the tasks a suite evaluates: 'slice' (the vertical slice's long-horizon tasks), 'sh', 'lh',
            'lh-1', 'lh-2', 'lh-3' (by level) or 'all'.
        seeds: evaluation seeds.
        trials: layouts per seed.
        budget: decisions per episode (0: 25 short-horizon, 50 long-horizon).
        checkpoint: a folder holding region/, matcher/ and router/ runs (default: the committed tiny models).
        positioning: post-contact regions through the positioning network, and a held object (not the TCP) brought
            where the demo's went (its offset in the live hand registered; --no-positioning: neither).
        matcher: the pose estimator: 'learned', 'registration' or 'hybrid' (see 'manilong eval').
        relative_moves: carry gripper-only and uncollision-checked demo motions relative to the live gripper
            (--no-relative-moves: every action by its region).
        regions: where each demo frame's region comes from: 'contact' or 'network' (see 'manilong eval').
        true_regions: the policy matches the oracle's ground-truth region of each demo frame instead of its own.
        workers: single-env worker processes (0: run in this process).
    """
    chosen = _chosen_tasks(tasks, suite)
    demos = {task: next(iter(one_shot_demos(data, task).values())) for task in chosen}
    make = policy_factory(
        policy,
        PolicyOptions(checkpoint, positioning, estimator=matcher, relative_moves=relative_moves, regions=regions),
    )
    config = dict(
        policy=policy,
        checkpoint=str(checkpoint) if checkpoint else "default",
        positioning=positioning,
        matcher=matcher,
        relative_moves=relative_moves,
        regions=regions,
    )
    result = run_diagnosis(policy, make, demos, out, Protocol(seeds, trials, budget), config, true_regions, workers)
    print(render_diagnosis(result))
    print(json.dumps(dict(out=str(out / "diagnosis.json"))))


@checked
def report(
    runs: Annotated[list[Path], tyro.conf.Positional, Exists("dir")],
    out: Annotated[Path | None, Output()] = None,
) -> None:
    """Markdown report (paper-style table, average rank, the paper's figures beside ours) and plots from the
    results.json of evaluation run folders.

    Args:
        runs: run folders written by 'manilong eval'; runs of one policy (say its SH and LH tasks) are merged.
        out: where report.md and the plots go (default: the first run folder).
    """
    print(render(runs, out or runs[0]))


COMMANDS = dict(
    tasks=tasks,
    solve=solve,
    generate=generate,
    dataset=dataset,
    decompose=decompose,
    labels=labels,
    demo=demo,
    bench=bench,
    train=train,
    validate=validate,
    eval=evaluate,
    diagnose=diagnose,
    report=report,
)


def main(argv: list[str] | None = None) -> None:
    """The 'manilong' entry point; '--debug' anywhere (or MANILONG_DEBUG=1) shows tracebacks of refused
    commands."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("MANILONG_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]
    errors = (
        UsageError,
        UnknownTaskError,
        DemoError,
        VLMError,
        PhaseError,
        LabelError,
        CheckpointError,
        TrainingDataError,
        TrainingError,
        ReportError,
        RunFolderError,
    )
    try:
        with one_line_parse_errors():
            tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="manilong", args=argv)
    except errors as err:
        if debug:
            raise
        print("manilong: error: " + " ".join(str(err).split()), file=sys.stderr)  # one line, whatever it quotes
        raise SystemExit(2) from None

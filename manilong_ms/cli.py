"""The ``manilong`` command line: ``tasks``, ``solve``, ``generate``, ``dataset check``, ``demo``, ``bench``."""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
import tyro
from tqdm import tqdm

from manilong_ms.eval.bench import GenerateBench, GpuBench, SimBench
from manilong_ms.eval.model_bench import ModelsBench
from manilong_ms.eval.rollout import EvalBench
from manilong_ms.train.config import NETWORKS, TrainConfig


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
    task: str | None = None,
    suite: Literal["slice"] | None = None,
    num_demos: int | None = None,
    split: Literal["train", "oneshot", "variations"] = "train",
    out: Path = Path("demos"),
    workers: int = 1,
    point_clouds: bool = True,
    video: bool = False,
) -> None:
    """Record scripted demonstrations into OUT (resumable: finished episodes are skipped) and write
    OUT/manifest.json. Either one TASK (NUM_DEMOS episodes of SPLIT; by default 10 of train, 1 of oneshot, and
    one per task variation of variations, where episode k shows variation k) or a whole SUITE: ``slice`` is the
    vertical slice (100 demos of each short-horizon training task, one demo of each long-horizon task, and the
    long-horizon evaluation seeds). Episode k always uses the same seed; see manilong_ms.datasets."""
    from manilong_ms.datasets import VARIATIONS, Job, Plan, slice_plan
    from manilong_ms.datasets import generate as run
    from manilong_ms.tasks.registry import get_task

    if (task is None) == (suite is None):
        raise SystemExit("manilong generate: give exactly one of --task or --suite")
    if suite == "slice":
        plan = slice_plan()
    else:
        variations = get_task(task).info().num_variations
        count = num_demos if num_demos is not None else {"train": 10, "oneshot": 1, VARIATIONS: variations}[split]
        if split == VARIATIONS and count > variations:
            raise SystemExit(f"manilong generate: {task} has {variations} variations, not {count}")
        plan = Plan([Job(task, split, count)])
    manifest = run(plan, out, workers=workers, point_clouds=point_clouds, video=video)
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


def decompose(
    demo: Annotated[list[Path], tyro.conf.UseAppendAction],
    method: Literal["rules", "vlm"] = "rules",
    json_out: Annotated[bool, tyro.conf.arg(name="json")] = False,
    tolerance: int = 2,
    plot: Path | None = None,
    vlm_fallback: bool = False,
) -> None:
    """Split demonstrations into pre-contact / grasping / post-contact phases and score the interaction
    boundaries against the true gripper events recorded during generation. DEMO: episode .h5 files or folders
    of them. PLOT: a timeline PNG of the first demo. The VLM is configured by MANILONG_VLM_BASE_URL,
    MANILONG_VLM_MODEL and OPENAI_API_KEY; with --vlm-fallback a failed VLM answer falls back to the rules."""
    from manilong_ms.decompose import boundary_scores, decompose_rules
    from manilong_ms.demos import DemoError, load_demo
    from manilong_ms.train.data import demo_signals
    from manilong_ms.visualize import plot_timeline
    from manilong_ms.vlm import VLMConfig, decompose_vlm

    files = [f for d in demo for f in (sorted(d.rglob("episode_??????.h5")) if d.is_dir() else [d])]
    if not files:
        raise DemoError(f"no demonstration files in {', '.join(map(str, demo))}")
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


def labels(
    demo: Annotated[list[Path], tyro.conf.UseAppendAction],
    step: int,
    radius: float = 0.05,
    plot: Path | None = None,
    json_out: Annotated[bool, tyro.conf.arg(name="json")] = False,
) -> None:
    """Ground-truth invariant region and correspondences of decision frame STEP of two demos of one task
    (``--demo A --demo B``); PLOT draws both clouds with the region and a sample of correspondences."""
    from manilong_ms.demos import load_demo
    from manilong_ms.labels import LabelError, label_pair
    from manilong_ms.visualize import plot_label_pair

    if len(demo) != 2:
        raise LabelError(f"give exactly two demos (--demo A --demo B), got {len(demo)}")
    a, b = load_demo(demo[0]), load_demo(demo[1])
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


def demo(
    out: Path = Path("demo_out"), task: str = "ManiLong-StackBlocks-v1", trials: int = 3, workers: int = 2
) -> None:
    """The main job, offline: one demonstration of an unseen long-horizon task (video and a picture of its first
    fused point cloud), then ManiLong-Shot (the committed tiny checkpoints), the replay baseline and the privileged
    oracle (the execution pipeline's ceiling) imitating it on TRIALS new layouts, a report with the success rates,
    and a video of an evaluation episode of each policy."""
    from manilong_ms.demos import episode_name, load_demo
    from manilong_ms.eval.report import render
    from manilong_ms.visualize import plot_point_cloud

    generate(task, num_demos=1, split="oneshot", out=out, video=True)
    split_dir = Path(out) / task / "oneshot"
    h5 = split_dir / f"{episode_name(0)}.h5"
    d = load_demo(h5)
    first = d.decisions[0]
    png = plot_point_cloud(
        first["xyz"],
        first["seg"],
        d.id_map,
        split_dir / f"{episode_name(0)}_pointcloud.png",
        title=f"{task} seed {d.seed}: first decision frame ({len(first['xyz'])} points)",
    )
    mp4 = split_dir / f"{episode_name(0)}.mp4"
    print(f"demonstration: {h5}\nvideo: {mp4 if mp4.exists() else '(not written)'}\npoint cloud: {png}")
    runs = []
    for policy in ("manilong", "replay", "oracle"):
        runs.append(Path(out) / "eval" / policy)
        evaluate(policy, runs[-1], Path(out), tasks=[task], seeds=1, trials=trials, workers=workers, videos=1)
    render(runs, Path(out) / "eval")
    for run in runs:
        result = json.loads((run / "results.json").read_text())["tasks"][task]
        print(f"{run.name:9s} success {result['success_mean']:.2f} on {result['episodes']} new layouts")
    videos = [str(v) for r in runs for v in sorted((r / "videos").glob("*.mp4"))]
    print(f"report: {Path(out) / 'eval' / 'report.md'}\nvideos: {', '.join(videos)}")


def dataset(
    action: tyro.conf.Positional[Literal["check"]],
    path: tyro.conf.Positional[Path],
    replay_states: bool = True,
) -> None:
    """Dataset tools. ``check DIR``: validate a dataset folder against its manifest (every episode readable,
    sizes and checksums, point clouds present, splits disjoint and, with --replay-states, each episode's seed
    reproducing its recorded initial state); prints every problem and exits 1 if there is any."""
    from manilong_ms.datasets import check_dataset

    problems = check_dataset(path, replay_states=replay_states)
    for line in problems:
        print(f"PROBLEM {line}")
    print(json.dumps(dict(dataset=str(path), ok=not problems, problems=len(problems))))
    if problems:
        raise SystemExit(1)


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
    """Benchmarks: ``sim`` (against ManiSkill's PickCube-v1), ``gpu`` (physx_cuda batching), ``generate``,
    ``models`` (network sizes and speeds, kernels against naive references), ``eval`` (where evaluation time goes)."""
    cmd.run()


def train(
    network: Annotated[Literal["region", "matcher", "router", "all"], tyro.conf.Positional],
    cfg: Annotated[TrainConfig, tyro.conf.arg(name="")],
) -> None:
    """Train NETWORK (region | matcher | router, or all three in sequence into OUT/<network>) on the SH train
    split of the dataset DATA; the training tables are built on first use into DATA/training. Resumes from
    OUT/last.pt. Config overrides like --optim.lr 3e-4; --config tiny|paper sets the backbone size."""
    from manilong_ms.train.trainer import train as run_training

    networks = NETWORKS if network == "all" else (network,)
    for name in networks:
        out = cfg.out / name if network == "all" else cfg.out
        record = run_training(dataclasses.replace(cfg, network=name, out=out))
        if record:
            print(json.dumps(record))


def validate(
    run: Path,
    data: Path,
    json_out: Annotated[bool, tyro.conf.arg(name="json")] = False,
    batch_size: int | None = None,
) -> None:
    """Recompute the validation metrics of the trained network(s) in RUN (a run folder, or a folder of them as
    written by ``train all``) on the held-out demos of the dataset DATA, next to the metrics recorded there.
    BATCH_SIZE defaults to the run's (the backbone voxelizes each batch on one grid, so batches of another size
    can change the last digits)."""
    from manilong_ms.train.checkpoint import CheckpointError, load_model
    from manilong_ms.train.data import VALIDATION_EVERY, build_training_data
    from manilong_ms.train.trainer import evaluate, objective_for

    runs = [run] if (run / "config.json").exists() else [run / n for n in NETWORKS if (run / n).exists()]
    if not runs:
        raise CheckpointError(f"{run} is not a run folder (no config.json) and holds none")
    report = []
    for r in runs:
        network, model, config = load_model(r)
        # runs from before the hold-out was configurable used the default
        table = build_training_data(data, validation_every=config.get("validation_every", VALIDATION_EVERY))
        cfg = dataclasses.replace(TrainConfig(data=data, out=r), network=network, points=config["points"])
        cfg = dataclasses.replace(cfg, **{network: type(getattr(cfg, network))(**config[network])})
        size = batch_size or config["batch_size"]
        metrics = evaluate(objective_for(cfg), model, table, table.split(True), torch.device("cpu"), size)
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


def evaluate(
    policy: Literal["manilong", "imop", "replay", "oracle"],
    out: Path,
    data: Path,
    tasks: list[str] | None = None,
    suite: Literal["slice"] | None = None,
    seeds: int = 5,
    trials: int = 25,
    budget: int = 0,
    workers: int = 1,
    checkpoint: Path | None = None,
    positioning: bool = True,
    decompose: Literal["rules", "vlm"] = "rules",
    videos: int = 1,
    all_variations: bool = False,
    num_envs: int = 0,
    backend: Literal["auto", "cuda", "cpu"] = "auto",
    wandb_mode: Literal["offline", "online", "disabled"] = "offline",
) -> None:
    """One-shot evaluation of POLICY on TASKS (or the SUITE's long-horizon tasks), each imitating its one
    demonstration DATA/<task>/oneshot/episode_000000.h5 (with ALL_VARIATIONS: every variation v, imitating
    DATA/<task>/variations/episode_<v>.h5), SEEDS x TRIALS new layouts, at most BUDGET decisions (0: 25 SH /
    50 LH). CHECKPOINT: a folder holding region/, matcher/, router/ runs (default: the committed tiny models).
    Writes OUT/results.json, OUT/episodes.jsonl and VIDEOS mp4s per task to OUT/videos; rerunning skips finished
    episodes. WORKERS single-env processes run the episodes; with NUM_ENVS > 0 batches of NUM_ENVS episodes run in
    lockstep instead (BACKEND cuda: one physx_cuda env; cpu: single-env processes; auto: cuda when present), with
    WORKERS motion-planner processes; their videos come from re-running each task's first success and failure on
    a single CPU env."""
    from manilong_ms.datasets import SLICE_ONESHOT
    from manilong_ms.demos import DemoError
    from manilong_ms.eval.rollout import Protocol, evaluate_policy, one_shot_demos
    from manilong_ms.policy import policy_factory

    chosen = list(tasks or []) + (list(SLICE_ONESHOT) if suite == "slice" else [])
    if not chosen:
        raise DemoError("eval: give --tasks or --suite")
    demos = {task: one_shot_demos(data, task, all_variations) for task in chosen}
    make = policy_factory(policy, checkpoint, positioning, decompose)
    config = dict(
        policy=policy,
        checkpoint=str(checkpoint) if checkpoint else "default",
        positioning=positioning,
        decompose=decompose,
    )
    protocol = Protocol(seeds, trials, budget, videos, all_variations)
    results = evaluate_policy(policy, make, demos, out, protocol, workers, config, wandb_mode, num_envs, backend)
    for task, row in results["tasks"].items():
        print(
            f"{task:34s} success {row['success_mean']:.2f} ± {row['success_std']:.2f} over {row['episodes']} episodes"
        )
    print(json.dumps(dict(out=str(out), summary=results["summary"])))


def diagnose(
    out: Path,
    data: Path,
    policy: Literal["manilong", "imop"] = "manilong",
    tasks: list[str] | None = None,
    suite: Literal["slice"] | None = None,
    seeds: int = 1,
    trials: int = 10,
    budget: int = 0,
    checkpoint: Path | None = None,
    positioning: bool = True,
    true_regions: bool = False,
    workers: int = 1,
) -> None:
    """Where POLICY's perception loses: the privileged oracle drives SEEDS x TRIALS evaluation episodes of each
    task (as in ``eval``), POLICY acts beside it on the same observations, and per decision its demo step and pose
    are compared with the oracle's. TRUE_REGIONS: POLICY matches the oracle's ground-truth region of each demo
    frame instead of its predicted one. Writes OUT/diagnosis.json (routing accuracy, pose errors over all
    decisions, the correctly routed ones and per phase), OUT/diagnosis.md (printed), OUT/diagnosis.png and
    OUT/episodes.jsonl; resumable. WORKERS single-env processes run the episodes (0: this process)."""
    from manilong_ms.datasets import SLICE_ONESHOT
    from manilong_ms.demos import DemoError
    from manilong_ms.eval.diagnose import diagnose as run
    from manilong_ms.eval.diagnose import render_diagnosis
    from manilong_ms.eval.rollout import Protocol, one_shot_demos
    from manilong_ms.policy import policy_factory

    chosen = list(tasks or []) + (list(SLICE_ONESHOT) if suite == "slice" else [])
    if not chosen:
        raise DemoError("diagnose: give --tasks or --suite")
    demos = {task: next(iter(one_shot_demos(data, task).values())) for task in chosen}
    make = policy_factory(policy, checkpoint, positioning)
    config = dict(policy=policy, checkpoint=str(checkpoint) if checkpoint else "default", positioning=positioning)
    result = run(policy, make, demos, out, Protocol(seeds, trials, budget), config, true_regions, workers)
    print(render_diagnosis(result))
    print(json.dumps(dict(out=str(out / "diagnosis.json"))))


def report(runs: Annotated[list[Path], tyro.conf.Positional], out: Path | None = None) -> None:
    """Markdown report (paper-style table, average rank, the paper's figures beside ours) and a bar plot from the
    results.json of each run folder in RUNS, into OUT (default: the first run folder)."""
    from manilong_ms.eval.report import render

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


def main() -> None:
    from manilong_ms.decompose import PhaseError
    from manilong_ms.demos import DemoError
    from manilong_ms.eval.report import ReportError
    from manilong_ms.eval.rollout import RunFolderError
    from manilong_ms.labels import LabelError
    from manilong_ms.tasks.registry import UnknownTaskError
    from manilong_ms.train.checkpoint import CheckpointError
    from manilong_ms.train.data import TrainingDataError
    from manilong_ms.train.trainer import TrainingError
    from manilong_ms.vlm import VLMError

    errors = (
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
        tyro.extras.subcommand_cli_from_dict(COMMANDS, prog="manilong")
    except errors as err:
        print(f"manilong: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None

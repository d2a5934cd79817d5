"""Training examples of the three networks, built once from a demonstration dataset and stored as TensorDict memmaps.

From the SH tasks' ``train`` split of a dataset folder (``manilong generate``), every demo's decision frames become
rows of ``frames`` (cloud, robot state, TCP pose, the action's pose, gripper and collision flags, phase type), and
every decision frame k of a demo a paired with the same frame of a partner demo b of the same task becomes a row
of ``pairs`` (ground-truth invariant regions of both and, for every point of a, its corresponding point in b).
One table serves all three networks:

- region prediction: (frame k of a, frame k+1 of a) -> region of a at k; post-contact pairs use the positioning net;
- region matching: region of a at k -> b's cloud at k, with the correspondences and b's action pose as targets;
- state routing: a's decision frames as the demo, b's frame k as the live state, target k.

The decision frames (one before every waypoint) are the macro-steps: point clouds exist only there, and the policy
acts there. Every 10th demo of a task (index % 10 == 9; ``validation_every``) is held out for validation, paired
only with held-out demos. Building goes task by task into shards (``shards/<task>.pt``, written atomically), so an
interrupted build resumes; the tables are assembled from the shards at the end. ``meta.json`` records the source
manifest checksum.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from tqdm import tqdm

from manilong_ms.cache import atomic_path, atomic_write_text
from manilong_ms.datasets import MANIFEST, file_sha256
from manilong_ms.demos import Demo, load_demo
from manilong_ms.frames import demo_frames
from manilong_ms.labels import LabelError, label_pair

FORMAT = "manilong-ms training data v1"
VALIDATION_EVERY = 10
"""demo index % VALIDATION_EVERY == VALIDATION_EVERY - 1 is held out"""


class TrainingDataError(ValueError):
    """The dataset folder cannot be turned into training data, or built data is missing or stale."""


def pair_rows(a: Demo, b: Demo, first_a: int, first_b: int) -> tuple[dict[str, np.ndarray], list[str]]:
    """Rows of ``pairs`` for every decision frame of a that has a next frame, and the label problems skipped."""
    rows, problems = [], []
    for k in range(len(a.decisions) - 1):
        try:
            label = label_pair(a, b, k)
        except LabelError as err:
            problems.append(f"{a.task_id} seeds {a.seed}/{b.seed} frame {k}: {err}")
            continue
        match = np.full(len(label.mask_a), -1, dtype=np.int16)
        match[label.pairs[:, 0]] = label.pairs[:, 1]
        rows.append(
            dict(
                frame_a=first_a + k,
                frame_b=first_b + k,
                region_a=label.mask_a,
                region_b=label.mask_b,
                match=match,
                displacement=np.float32(label.displacement),
            )
        )
    if not rows:
        return {}, problems
    return {key: np.stack([r[key] for r in rows]) for key in rows[0]}, problems


def _sh_tasks(manifest: dict) -> list[str]:
    return sorted(t for t, info in manifest["tasks"].items() if info["level"] == "SH" and "train" in info["splits"])


def _atomic_torch_save(obj: object, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _build_shard(dataset: Path, task: str, task_index: int, episodes: list[dict], every: int) -> dict:
    demos = []
    for ep in tqdm(episodes, desc=f"load {task}", leave=False):
        demos.append((ep["index"], load_demo(dataset / ep["files"]["h5"]["path"])))
    frames, pairs, problems, first = [], [], [], {}
    offset = 0
    for index, demo in demos:
        first[index] = offset
        rows = demo_frames(demo, index, task_index, index % every == every - 1)
        frames.append(rows)
        offset += len(rows["step"])
    for held_out in (False, True):
        group = [(i, d) for i, d in demos if (i % every == every - 1) == held_out]
        for j, (ia, a) in enumerate(tqdm(group, desc=f"label {task}", leave=False)):
            ib, b = group[(j + 1) % len(group)]
            if ib == ia:
                continue
            if [f["label"] for f in a.decisions] != [f["label"] for f in b.decisions]:
                problems.append(f"{task} seeds {a.seed}/{b.seed}: different waypoint sequences, not paired")
                continue
            rows, skipped = pair_rows(a, b, first[ia], first[ib])
            problems += skipped
            if rows:
                pairs.append(rows)
    if not pairs:
        raise TrainingDataError(f"{task}: no labelled pair of demos (problems: {problems[:3]})")
    return dict(frames=_concat(frames), pairs=_concat(pairs), problems=problems, num_frames=offset)


def _concat(parts: list[dict[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.concatenate([p[k] for p in parts])) for k in parts[0]}


@dataclass
class TrainingData:
    """The built tables: ``frames`` and ``pairs`` (TensorDict memmaps) and ``meta``."""

    root: Path
    frames: TensorDict
    pairs: TensorDict
    meta: dict

    @property
    def tasks(self) -> list[str]:
        return self.meta["tasks"]

    def split(self, validation: bool) -> torch.Tensor:
        """Indices of the pairs of the training (False) or held-out validation (True) demos."""
        held = self.frames["validation"][self.pairs["frame_a"]]
        return torch.nonzero(held == validation).squeeze(1)


def build_training_data(
    dataset: Path, out: Path | None = None, validation_every: int = VALIDATION_EVERY
) -> TrainingData:
    """Builds (or resumes building, or just opens) the training tables of ``dataset`` in ``out``
    (default ``dataset/training``); demo index % validation_every == validation_every - 1 is held out."""
    dataset = Path(dataset)
    if not (dataset / MANIFEST).exists():
        raise TrainingDataError(f"{dataset} has no {MANIFEST}: not a dataset folder made by manilong generate")
    out = Path(out) if out is not None else dataset / "training"
    manifest_sha = file_sha256(dataset / MANIFEST)
    key = dict(manifest_sha256=manifest_sha, validation_every=validation_every)
    meta_path = out / "meta.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
        if all(meta.get(k) == v for k, v in key.items()):
            return open_training_data(out)
    manifest = json.loads((dataset / MANIFEST).read_text())
    tasks = _sh_tasks(manifest)
    if not tasks:
        raise TrainingDataError(f"{dataset}: no short-horizon task with a train split in {MANIFEST}")
    shards = []
    for i, task in enumerate(tqdm(tasks, desc="training data")):
        shard_path = out / "shards" / f"{task}.pt"
        shard = torch.load(shard_path, weights_only=False) if shard_path.exists() else None
        if shard is None or any(shard.get(k) != v for k, v in key.items()):
            episodes = manifest["tasks"][task]["splits"]["train"]["episodes"]
            shard = dict(_build_shard(dataset, task, i, episodes, validation_every), **key)
            _atomic_torch_save(shard, shard_path)
        shards.append(shard)
    offsets = np.cumsum([0] + [s["num_frames"] for s in shards[:-1]])
    frames = {k: torch.cat([s["frames"][k] for s in shards]) for k in shards[0]["frames"]}
    pairs = {k: torch.cat([s["pairs"][k] for s in shards]) for k in shards[0]["pairs"]}
    shift = torch.cat([torch.full((len(s["pairs"]["frame_a"]),), int(o)) for s, o in zip(shards, offsets, strict=True)])
    pairs["frame_a"], pairs["frame_b"] = pairs["frame_a"] + shift, pairs["frame_b"] + shift
    for name, table in (("frames", frames), ("pairs", pairs)):
        TensorDict(table, batch_size=[len(next(iter(table.values())))]).memmap(out / name, existsok=True)
    problems = [p for s in shards for p in s["problems"]]
    meta = dict(
        format=FORMAT,
        dataset=str(dataset.resolve()),
        manifest_sha256=manifest_sha,
        tasks=tasks,
        num_frames=len(frames["step"]),
        num_pairs=len(pairs["frame_a"]),
        points=int(frames["xyz"].shape[1]),
        validation_every=validation_every,
        problems=problems,
    )
    atomic_write_text(meta_path, json.dumps(meta, indent=2))
    return open_training_data(out)


def open_training_data(root: Path) -> TrainingData:
    """Opens built training tables; raises TrainingDataError naming what is missing."""
    root = Path(root)
    meta_path = root / "meta.json"
    if not meta_path.exists():
        raise TrainingDataError(f"{root} holds no built training data (no meta.json)")
    meta = json.loads(meta_path.read_text())
    if meta.get("format") != FORMAT:
        raise TrainingDataError(f"{root}: training data format {meta.get('format')!r}, expected {FORMAT!r}")
    try:
        frames, pairs = TensorDict.load_memmap(root / "frames"), TensorDict.load_memmap(root / "pairs")
    except (FileNotFoundError, RuntimeError, KeyError) as err:
        raise TrainingDataError(f"{root}: the training tables are missing or corrupt ({err})") from err
    return TrainingData(root, frames, pairs, meta)

#!/usr/bin/env bash
# The GPU measurements this package cannot take on CPU, as one script of at most 10 minutes for a lent device
# (see README, "GPU"): physx_cuda batching of every task, the batched one-shot rollouts of every task against the
# CPU pool, then StackBlocks' batches of 16 / 64 / 256 (PYTHON: an interpreter with this package and a CUDA torch;
# default .venv/bin/python). Each stage has its own time limit and writes its JSON as it goes, so a stage cut
# short keeps what it measured.
set -uo pipefail
cd "$(dirname "$0")/.."
py=${PYTHON:-.venv/bin/python}
out=${OUT:-gpu_out}
mkdir -p "$out/data"
timeout 200 "$py" -m manilong_ms bench gpu --json | tee "$out/bench_gpu.json"
timeout 280 "$py" -m manilong_ms bench eval --suite all --data "$out/data" --policies oracle --episodes 1 --budget 4 \
  --workers 8 --num-envs 16 --out "$out/bench_eval_suite.json" > "$out/bench_eval_suite.log" 2>&1
tail -n 40 "$out/bench_eval_suite.log"
timeout 100 "$py" -m manilong_ms bench eval --data "$out/data" --policies oracle replay --episodes 4 --workers 8 \
  --num-envs 16 64 256 --out "$out/bench_eval.json"

#!/usr/bin/env bash
# The GPU measurements this package cannot take on CPU, as one script for a lent device (see README, "GPU"):
# physx_cuda batching of every task, then the batched one-shot rollouts against the CPU pool in the same run
# (PYTHON: an interpreter with this package and a CUDA torch; default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-gpu_out}
mkdir -p "$out"
"${PYTHON:-.venv/bin/python}" -m manilong_ms bench gpu --json | tee "$out/bench_gpu.json"
"${PYTHON:-.venv/bin/python}" -m manilong_ms bench eval --json --policies oracle replay --episodes 4 --workers 8 --num-envs 16 64 256 \
  | tee "$out/bench_eval.json"

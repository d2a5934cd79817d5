"""GPU check: ``python -m manilong_ms.eval.gpu_check`` is ``manilong bench gpu`` (skips without CUDA)."""

import tyro

from manilong_ms.eval.bench import GpuBench

if __name__ == "__main__":
    tyro.cli(GpuBench).run()

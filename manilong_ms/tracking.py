"""wandb runs without wandb's banners: one line says where the run is (offline: its folder and how to upload it)."""

from __future__ import annotations

import sys


def wandb_run(**init_kwargs):
    """``wandb.init(**init_kwargs)`` with wandb's own console output off, and one line to stderr naming the run."""
    import wandb  # lazily: wandb takes seconds to import and only a logged run needs it

    run = wandb.init(settings=wandb.Settings(silent=True), **init_kwargs)
    if init_kwargs.get("mode") == "offline":
        folder = run.settings.sync_dir
        print(f"wandb: offline run in {folder} (upload it with: wandb sync {folder})", file=sys.stderr)
    else:
        print(f"wandb: run {run.url}", file=sys.stderr)
    return run

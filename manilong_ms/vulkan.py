"""Picks a Vulkan driver before SAPIEN loads: the GPU's when one is installed, else Mesa lavapipe."""

from __future__ import annotations

import logging
import os
from pathlib import Path

log = logging.getLogger("manilong_ms")
ICD_DIRS = [Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d")]
LAVAPIPE_ICD = Path("/usr/share/vulkan/icd.d/lvp_icd.json")


def _render_nodes() -> list[Path]:
    """DRM render nodes: present when a GPU (with Mesa's hardware Vulkan drivers) is there."""
    return list(Path("/dev/dri").glob("renderD*"))


def select_vulkan_driver() -> str | None:
    """Sets ``VK_ICD_FILENAMES`` to lavapipe when no GPU Vulkan driver is present; returns the choice."""
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES")
    icds = [p for d in ICD_DIRS if d.is_dir() for p in d.glob("*.json")]
    has_gpu = any("nvidia" in p.name for p in icds) or bool(_render_nodes())
    if has_gpu:
        return None
    if not LAVAPIPE_ICD.exists():
        log.warning("no Vulkan driver found; rendering will fail. Run 'make setup' (installs Mesa lavapipe).")
        return None
    os.environ["VK_ICD_FILENAMES"] = str(LAVAPIPE_ICD)
    log.info("no GPU Vulkan driver found, rendering on the CPU with Mesa lavapipe (%s)", LAVAPIPE_ICD)
    return str(LAVAPIPE_ICD)

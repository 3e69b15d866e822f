"""Recorder for grid drapes: on each finished ``grid_wave_drape`` step it writes, into the run
record, the wave picture (touchdown times), the shear map, the quality report and the cups'
targets and achieved positions."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drapecell.api import hookimpl

_run_dirs: dict[str, Path] = {}


@hookimpl
def drapecell_run_started(run_id: str, run_dir: str) -> None:
    _run_dirs[run_id] = Path(run_dir)


@hookimpl
def drapecell_step_finished(run_id: str, index: int, skill: str, result) -> None:
    design = getattr(result, "design", None)
    out = _run_dirs.get(run_id)
    if design is None or out is None:
        return
    from drapecell.api import shear_picture, wave_picture

    wave_picture(design, out / f"step{index}_wave.png")
    shear_picture(design, out / f"step{index}_shear.png")
    (out / f"step{index}_quality.json").write_text(json.dumps(result.metrics, indent=2, default=float) + "\n")
    arrays = {
        "targets": design.targets,
        "cup_uv": design.cup_uv,
        "active": design.active,
        "touch_strokes": design.preshape.touch,
        "pre_strokes": design.preshape.pre,
    }
    if getattr(result, "achieved", None) is not None:
        arrays["achieved"] = result.achieved
    np.savez_compressed(out / f"step{index}_cups.npz", **arrays)


@hookimpl
def drapecell_run_finished(run_id: str) -> None:
    _run_dirs.pop(run_id, None)

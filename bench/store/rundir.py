"""Reading a run directory: its references, manifest, stage marks and image artifacts, and the order of its rows.

What :mod:`bench.run.runner` and :mod:`bench.cost.equal_cost` write (see
:mod:`bench.store.layout`), read back for the plots, the report, the
leaderboard, ``check``, the equal-cost tables and the studies, so that none of
them reads a run through another's module.
"""

from __future__ import annotations

import json
import math

import numpy as np

from oracle.errors import ConfigError

from bench.store.layout import RunLayout
from bench.store.results import ok_rows, read_results

__all__ = [
    "PAPER_SAMPLERS",
    "sampler_base",
    "read_references",
    "read_floors",
    "noise_floor_of",
    "read_manifest",
    "read_stages",
    "sampler_order",
    "scene_names",
    "checkpoints_of",
    "load_reference",
    "load_checkpoint",
    "checkpoint_images",
]

# The DCM paper's own comparison (Section 3.3) plus the random floor; tables and figures list them first.
PAPER_SAMPLERS = ("dcm", "painter", "adaptive", "stratified", "random")


def sampler_base(spec):
    """Sampler name of a spec, without parameters or ``+reconstructor``."""
    return spec.split("[")[0].split("+")[0].strip()


# -- JSON files ----------------------------------------------------------------------------------------------------
def read_references(run_dir):
    """``RUN_DIR/references.json`` as a dict (empty if the run has none)."""
    path = RunLayout(run_dir).references
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ConfigError(f"run_dir: {str(path)!r} is not valid JSON ({exc})") from None


def read_floors(run_dir):
    """Per scene, the reference's noise floor of each metric (``references.json``; empty where absent).

    Returns
    -------
    floors : dict of str to dict of str to float
    """
    out = {}
    for scene, entry in read_references(run_dir).items():
        floor = (entry or {}).get("floor") or {}
        out[scene] = {m: float(v) for m, v in floor.items() if isinstance(v, (int, float)) and math.isfinite(v)}
    return out


def noise_floor_of(refs, scene, metric):
    """The reference's noise floor of ``metric`` from references.json data, or None."""
    try:
        return float(refs[scene]["floor"][metric])
    except (KeyError, TypeError, ValueError):
        return None


def read_manifest(run_dir):
    """``RUN_DIR/manifest.json`` as a dict, or None if the run has none.

    Raises
    ------
    ConfigError
        The file is not valid JSON.
    """
    path = RunLayout(run_dir).manifest
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        raise ConfigError(f"{path}: not valid JSON") from None


def read_stages(run_dir, scene, sampler, seed):
    """A run's stage marks (``stages.json``: stage name -> evaluated pixels), or None if absent or unreadable."""
    path = RunLayout(run_dir).stages_json(scene, sampler, seed)
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        return None


# -- rows ----------------------------------------------------------------------------------------------------------
def sampler_order(rows):
    """Sampler specs in display order: the paper's samplers first, then the rest as they appear."""
    seen = list(dict.fromkeys(r["sampler"] for r in rows))

    def key(spec):
        base = sampler_base(spec)
        rank = PAPER_SAMPLERS.index(base) if base in PAPER_SAMPLERS else len(PAPER_SAMPLERS)
        return (rank, seen.index(spec))

    return sorted(seen, key=key)


def scene_names(rows):
    """Scenes in the order they appear."""
    return list(dict.fromkeys(r["scene"] for r in rows))


def checkpoints_of(rows, scene):
    """Sorted distinct checkpoint percentages of ``scene``'s successful rows."""
    return sorted({r["checkpoint_pct"] for r in ok_rows(rows) if r["scene"] == scene and
                   math.isfinite(r["checkpoint_pct"])})


# -- image artifacts -----------------------------------------------------------------------------------------------
def load_reference(run_dir, scene):
    """The filtered reference output image ``out`` (h, w, 3) float32 of ``scene``."""
    path = RunLayout(run_dir).reference_npz(scene)
    if not path.is_file():
        raise ConfigError(f"scene: no reference artifact for {scene!r} (expected {str(path)!r})")
    with np.load(path) as z:
        return z["out"].astype(np.float32, copy=False)


def load_checkpoint(run_dir, scene, sampler, seed, checkpoint):
    """One checkpoint's artifact.

    Returns
    -------
    out : (h, w, 3) float32 ndarray
        Filtered approximation.
    mask : (H, W) bool ndarray
        Evaluated work-image pixels.
    """
    path = RunLayout(run_dir).checkpoint_npz(scene, sampler, seed, checkpoint)
    if not path.is_file():
        raise ConfigError(f"checkpoint: no artifact for {scene}/{sampler}/seed {seed} at {checkpoint:g}% "
                         f"(expected {str(path)!r})")
    with np.load(path) as z:
        out = z["out"].astype(np.float32, copy=False)
        shape = tuple(int(v) for v in z["work_shape"])
        mask = np.unpackbits(z["mask"].ravel(), count=shape[0] * shape[1]).reshape(shape).astype(bool)
    return out, mask


def checkpoint_images(run_dir, scene, checkpoint, *, rows=None, seed=None, samplers=None):
    """Artifacts of every sampler of ``scene`` at ``checkpoint``, one seed each.

    Parameters
    ----------
    run_dir : str or Path
    scene : str
    checkpoint : float
    rows : list of dict, optional
        Rows of the run (read if not given).
    seed : int, optional
        Default: each sampler's smallest seed that has the artifact.
    samplers : sequence of str, optional
        Default: every sampler with an artifact, in display order.

    Returns
    -------
    images : list of dict
        Keys ``sampler``, ``seed``, ``out``, ``mask``, ``row`` (the CSV row).
    """
    rows = ok_rows(read_results(run_dir) if rows is None else rows)
    lay = RunLayout(run_dir)
    mine = [r for r in rows if r["scene"] == scene and r["checkpoint_pct"] == float(checkpoint)]
    if not mine:
        raise ConfigError(f"checkpoint: {checkpoint:g}% was not measured on scene {scene!r}; measured: "
                         f"{', '.join(f'{c:g}' for c in checkpoints_of(rows, scene)) or '(none)'}")
    order = sampler_order(mine)
    if samplers is not None:
        bad = [s for s in samplers if s not in order]
        if bad:
            raise ConfigError(f"samplers: {', '.join(bad)} not in this run; valid: {', '.join(order)}")
        order = list(samplers)
    found = []
    for sampler in order:
        seeds = sorted(r["seed"] for r in mine if r["sampler"] == sampler)
        if seed is not None:
            seeds = [s for s in seeds if s == int(seed)]
        for s in seeds:
            if lay.checkpoint_npz(scene, sampler, s, checkpoint).is_file():
                out, mask = load_checkpoint(run_dir, scene, sampler, s, checkpoint)
                row = next(r for r in mine if r["sampler"] == sampler and r["seed"] == s)
                found.append({"sampler": sampler, "seed": s, "out": out, "mask": mask, "row": row})
                break
    if not found:
        raise ConfigError(f"checkpoint: no image artifacts for scene {scene!r} at {checkpoint:g}%")
    return found

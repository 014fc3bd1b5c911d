"""Why DCM falls behind its peers as the budget grows: its curve, where its budget and error go, how blocky its residual is.

Usage::

    python -m studies.curve_diagnosis SCENE [SCENE ...] -o RUN_DIR [--checkpoints 2,4,...] [--jobs 1]
    python -m studies.curve_diagnosis --config bench/configs/split.toml --matrix tune -o RUN_DIR
    python -m studies.curve_diagnosis -o RUN_DIR --no-run        # the tables of an existing run

SCENE is a built-in name, a reference EXR or a Mitsuba XML file. The scores
come from ``dcm-bench run`` (``--resume``) into RUN_DIR, for ``dcm``, the
same pixels with other reconstructions (``dcm+linear``, ``dcm+biharmonic``,
``dcm+fsr``: placement against reconstruction) and the peers ``painter``,
``adaptive``, ``stratified``, ``random``; the study only reads them
(:mod:`bench.store`). Four tables follow, per checkpoint:

1. **curve**: rel L1 / FLIP of each spec and ``dcm``'s ratio to the best
   peer (geometric mean over the scenes, raw and with the references' noise
   floor as in :mod:`studies.geomean`);
2. **interpolant**: ``dcm`` against the best of its own pixels' other
   reconstructions, and **placement** at equal reconstruction:
   ``dcm+linear`` against the best of ``painter``, ``stratified`` and
   ``random``, which all reconstruct by Delaunay-linear interpolation too;
3. **schedule**: where the pixels ``dcm`` evaluated since the previous
   checkpoint went (on the lines of the 8-, 4- and 2-pixel block grid, or
   off them; in 8x8 blocks that are smooth, untested edge, simple edge or
   complex), against where its error is (work-image abs error and output
   FLIP in the same 8x8 block classes). ``dcm`` is stepped here a second
   time, on the same reference and seed, to read its block tables; its
   output image is checked against the run's artifact;
4. **structure**: how much the residual follows the block grid, for
   ``dcm``, ``adaptive``, ``stratified`` and ``painter``, from the run's
   output-image artifacts: the error per pixel on output pixels crossed by
   a line of the 8-pixel work grid over the error per pixel elsewhere, and
   the coefficient of variation of the mean error over the grid's phases
   (the output image's ``lcm(8, scale) / scale`` phases in each direction;
   0 for a residual that does not know where the blocks are), each for the
   abs error and for the FLIP map.

It reads the reference to score, so it is a diagnostic, not a sampler.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np

from bench.run.registry import make_sampler
from bench.run.sources import load_reference, output_image, scale_of, scene_source
from bench.store.results import ok_rows, read_results
from bench.store.rundir import load_checkpoint, read_references
from bench.store.rundir import load_reference as load_reference_out
from dcm.elements import SMOOTH
from oracle import PixelOracle
from studies.geomean import table as ratio_table

# FLIP's OpenMP threads busy-wait by default (bench.measure.metrics.flip); set before libgomp loads
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
import flip_evaluator  # noqa: E402

CHECKPOINTS = (2, 4, 6, 8, 10, 15, 20, 30)
RECONS = ("dcm", "dcm+linear", "dcm+biharmonic", "dcm+fsr")
PEERS = ("painter", "adaptive", "stratified", "random")
SPECS = RECONS + PEERS
STRUCTURE = ("dcm", "adaptive", "stratified", "painter")
GRID = ("8-lines", "4-lines", "2-lines", "off-grid")
BLOCKS = ("smooth", "untested edge", "simple edge", "complex")


# -- running -------------------------------------------------------------------------------------------------------
def run(out, *, scenes=(), config=None, matrix=None, checkpoints=CHECKPOINTS, specs=SPECS, jobs=1):
    """``dcm-bench run --resume --no-report`` of ``specs`` on the scenes into ``out``."""
    cmd = [sys.executable, "-m", "bench.cli", "run", "--resume", "--no-report", "--jobs", str(jobs),
           "--checkpoints", ",".join(f"{c:g}" for c in checkpoints), "-o", str(out)]
    if config:
        cmd += ["--config", str(config), "--matrix", matrix or "default"]
    for s in scenes:
        cmd += ["--scene", str(s)]
    for s in specs:
        cmd += ["--sampler", s]
    subprocess.run(cmd, check=True)


def config_scenes(config, matrix):
    """The scene arguments of ``[matrix.M]``, paths resolved against the config file."""
    with open(config, "rb") as fh:
        scenes = tomllib.load(fh)["matrix"][matrix]["scenes"]
    base = Path(config).resolve().parent
    return [str((base / s).resolve()) if s.lower().endswith((".exr", ".xml")) else s for s in scenes]


def scene_label(scene):
    """The ``scene`` column a scene argument gets (file stem for EXR and XML paths)."""
    return Path(scene).stem if str(scene).lower().endswith((".exr", ".xml")) else str(scene)


# -- 1, 2: the curve and the interpolant ---------------------------------------------------------------------------
def scores(run_dir):
    """``{(scene, sampler, pct): (rel_l1, flip)}`` of seed 0."""
    return {(r["scene"], r["sampler"], float(r["checkpoint_pct"])): (r["rel_l1"], r["flip"])
            for r in ok_rows(read_results(run_dir)) if int(r["seed"]) == 0}


def curve_ratios(run_dir, scenes, checkpoints, *, use_floor):
    """``{pct: ({metric: geomean}, {metric: (worst ratio, scene)}, {metric: rows})}`` of dcm against the best peer."""
    out = {}
    for pct in checkpoints:
        rows, geo = ratio_table([run_dir], target="dcm", others=PEERS, checkpoint=pct, scenes=scenes,
                                use_floor=use_floor)
        worst = {}
        for s, metric, _t, _who, _best, ratio, _f in rows:
            if metric not in worst or ratio > worst[metric][0]:
                worst[metric] = (ratio, s)
        out[pct] = (geo, worst, rows)
    return out


# -- 3: the schedule -----------------------------------------------------------------------------------------------
def grid_class(shape):
    """(H, W) int8: 0 on a line of the 8-pixel block grid (the image's last row and column included), 1 on a
    4-line, 2 on a 2-line, 3 off the grid (odd row and column)."""
    H, W = shape
    r = np.arange(H)[:, None]
    c = np.arange(W)[None, :]
    cls = np.full((H, W), 3, np.int8)
    for k, s in ((2, 2), (1, 4), (0, 8)):
        on = (r % s == 0) | (c % s == 0)
        if s == 8:
            on = on | (r == H - 1) | (c == W - 1)
        cls[on] = k
    return cls


def block_class(sampler, shape):
    """(H, W) int8 class (index into :data:`BLOCKS`) of the 8x8 block of each pixel, half-open blocks."""
    lv = sampler._levels[0]
    kind = np.where(lv.kind == SMOOTH, 0, np.where(lv.complex, 3, np.where(lv.tested, 2, 1))).astype(np.int8)
    H, W = shape
    nr = np.unique(lv.r0).size
    nc = np.unique(lv.c0).size
    br = np.minimum(np.arange(H) // sampler.block, nr - 1)
    bc = np.minimum(np.arange(W) // sampler.block, nc - 1)
    return kind[br[:, None] * nc + bc[None, :]]


def flip_map(ref_out, out):
    """HDR-FLIP error map, as :func:`bench.measure.metrics.flip` computes its mean."""
    ref = np.ascontiguousarray(np.clip(ref_out, 0, None), dtype=np.float32)
    app = np.ascontiguousarray(np.clip(out, 0, None), dtype=np.float32)
    m, mean, _ = flip_evaluator.evaluate(ref, app, "HDR", applyMagma=False)
    return np.asarray(m, np.float64).reshape(ref.shape[:2]), float(mean)


def _shares(labels, weights, n):
    tot = float(weights.sum())
    return [float(weights[labels == k].sum()) / tot if tot > 0 else 0.0 for k in range(n)]


def schedule(ref, checkpoints, *, spec="dcm", seed=0):
    """Per checkpoint: the stage, the new pixels' shares by grid line and by block class, the error's shares.

    Returns
    -------
    rows : list of dict
        Keys ``pct``, ``stage``, ``new`` (pixels since the previous checkpoint), ``grid_new`` (shares over
        :data:`GRID`), ``block_new``, ``block_pixels`` (share of the image), ``block_l1``, ``block_flip``
        (shares over :data:`BLOCKS`), ``grid_l1`` (abs error shares over :data:`GRID`), ``grid_pixels``,
        ``rel_l1``, ``flip`` (of the output image, to check against the run).
    """
    oracle = PixelOracle(ref)
    s = make_sampler(spec)
    s.bind(oracle, seed=seed)
    shape = ref.shape
    scale = scale_of(ref)
    ref_out = output_image(ref.radiance, scale=scale)
    gcls = grid_class(shape)
    prev = np.zeros(shape, bool)
    n_pix = shape[0] * shape[1]
    rows = []
    for pct in checkpoints:
        s.run_to(min(n_pix, max(1, int(round(pct / 100 * n_pix)))))
        img = s.reconstruct()
        mask = oracle.mask.copy()
        new = mask & ~prev
        prev = mask
        bcls = block_class(s, shape)
        err = np.abs(ref.radiance - img).sum(axis=-1).astype(np.float64)
        out = output_image(img, scale=scale)
        fmap, fmean = flip_map(ref_out, out)
        # each output pixel takes the class of the work pixel at its centre
        oh, ow = fmap.shape
        ocls = bcls[np.minimum(np.arange(oh) * scale + scale // 2, shape[0] - 1)[:, None],
                    np.minimum(np.arange(ow) * scale + scale // 2, shape[1] - 1)[None, :]]
        rows.append(dict(
            pct=pct, stage=str(s.stage), new=int(new.sum()),
            grid_new=_shares(gcls[new], np.ones(int(new.sum())), 4),
            block_new=_shares(bcls[new], np.ones(int(new.sum())), 4),
            block_pixels=_shares(bcls, np.ones(shape), 4),
            block_l1=_shares(bcls, err, 4), block_flip=_shares(ocls, fmap, 4),
            grid_l1=_shares(gcls, err, 4), grid_pixels=_shares(gcls, np.ones(shape), 4),
            rel_l1=float(np.abs(ref_out - out).sum() / np.abs(ref_out).sum()), flip=fmean,
        ))
    return rows


# -- 4: structure --------------------------------------------------------------------------------------------------
def line_rows(n_out, scale, block=8, n_work=None):
    """(n_out,) bool: output rows (or columns) whose work pixels include a line of the ``block`` grid."""
    n_work = n_out * scale if n_work is None else n_work
    first = np.arange(n_out) * scale
    hit = np.zeros(n_out, bool)
    for k in range(scale):
        w = first + k
        hit |= (w % block == 0) | (w == n_work - 1)
    return hit


def blockiness(emap, scale, block=8, work_shape=None):
    """``(on-line / off-line error per pixel, coefficient of variation over the grid's phases)`` of an error map."""
    oh, ow = emap.shape
    wh, ww = work_shape if work_shape is not None else (oh * scale, ow * scale)
    on = line_rows(oh, scale, block, wh)[:, None] | line_rows(ow, scale, block, ww)[None, :]
    dens = emap[on].mean() / max(emap[~on].mean(), 1e-30)
    p = math.lcm(block, scale) // scale
    h2, w2 = (oh // p) * p, (ow // p) * p
    ph = emap[:h2, :w2].reshape(h2 // p, p, w2 // p, p).mean(axis=(0, 2))
    return float(dens), float(ph.std() / max(ph.mean(), 1e-30))


def structure(run_dir, scene, checkpoints, samplers=STRUCTURE, seed=0):
    """``{(sampler, pct): (abs density ratio, abs phase CV, FLIP density ratio, FLIP phase CV, share of the
    evaluated pixels on the 8-lines, share off the grid)}`` from the run's artifacts."""
    refs = read_references(run_dir)
    ref_out = load_reference_out(run_dir, scene)
    meta = refs.get(scene, {})
    work_shape = tuple(meta.get("work_shape") or (ref_out.shape[0] * 3, ref_out.shape[1] * 3))
    scale = max(1, round(work_shape[0] / ref_out.shape[0]))
    res = {}
    for sp in samplers:
        for pct in checkpoints:
            try:
                out, _mask = load_checkpoint(run_dir, scene, sp, seed, pct)
            except Exception:  # a spec or checkpoint this run does not have
                continue
            aerr = np.abs(ref_out - out).sum(axis=-1).astype(np.float64)
            fmap, _ = flip_map(ref_out, out)
            g = grid_class(_mask.shape)[_mask]
            placed = (float(np.mean(g == 0)), float(np.mean(g == 3)))
            res[(sp, pct)] = (blockiness(aerr, scale, work_shape=work_shape)
                              + blockiness(fmap, scale, work_shape=work_shape) + placed)
    return res


# -- printing ------------------------------------------------------------------------------------------------------
def _pcts(checkpoints):
    return " | ".join(f"{c:g}%" for c in checkpoints)


def print_curve(sc, scenes, checkpoints):
    for scene in scenes:
        print(f"\n#### {scene}: rel L1 / FLIP\n")
        print(f"| spec | {_pcts(checkpoints)} |")
        print("|---|" + "---|" * len(checkpoints))
        for sp in SPECS:
            cells = [sc.get((scene, sp, float(c))) for c in checkpoints]
            if all(v is None for v in cells):
                continue
            print(f"| `{sp}` | " + " | ".join(f"{v[0]:.4f} / {v[1]:.4f}" if v else "" for v in cells) + " |")
        for m, name in ((0, "rel L1"), (1, "FLIP")):
            cells = []
            for c in checkpoints:
                t = sc.get((scene, "dcm", float(c)))
                peers = [(sc[(scene, p, float(c))][m], p) for p in PEERS if (scene, p, float(c)) in sc]
                if t is None or not peers:
                    cells.append("")
                    continue
                best, who = min(peers)
                cells.append(f"{t[m] / best:.2f} ({who})")
            print(f"| dcm / best peer, {name} | " + " | ".join(cells) + " |")


def print_ratios(run_dir, scenes, checkpoints):
    for use_floor, title in ((False, "as measured"), (True, "with the noise-floor rule")):
        r = curve_ratios(run_dir, scenes, checkpoints, use_floor=use_floor)
        print(f"\n#### dcm / best peer over {len(scenes)} scenes, {title}\n")
        print(f"| | {_pcts(checkpoints)} |")
        print("|---|" + "---|" * len(checkpoints))
        for metric, name in (("rel_l1", "rel L1"), ("flip", "FLIP")):
            print(f"| {name}, geomean | " + " | ".join(f"{r[c][0].get(metric, math.nan):.2f}" for c in checkpoints)
                  + " |")
            print(f"| {name}, worst | " + " | ".join(
                f"{r[c][1][metric][0]:.2f} ({r[c][1][metric][1]})" if metric in r[c][1] else "" for c in checkpoints)
                + " |")


def _ratio_table(sc, scenes, checkpoints, target, others, *, name_always, label=str):
    """Rows ``| scene | metric | target / best of others ... |``; the best's ``label`` always, or where it wins."""
    print(f"| scene | metric | {_pcts(checkpoints)} |")
    print("|---|---|" + "---|" * len(checkpoints))
    for scene in scenes:
        for m, name in ((0, "rel L1"), (1, "FLIP")):
            cells = []
            for c in checkpoints:
                t = sc.get((scene, target, float(c)))
                alt = [(sc[(scene, r, float(c))][m], r) for r in others if (scene, r, float(c)) in sc]
                if t is None or not alt:
                    cells.append("")
                    continue
                best, who = min(alt)
                shown = name_always or t[m] > best
                cells.append(f"{t[m] / best:.2f}" + (f" ({label(who)})" if shown else ""))
            print(f"| {scene} | {name} | " + " | ".join(cells) + " |")


def print_interpolant(sc, scenes, checkpoints):
    print("\n#### dcm against its own pixels' best other reconstruction (ratio; < 1: DCM's fill is better)\n")
    _ratio_table(sc, scenes, checkpoints, "dcm", RECONS[1:], name_always=False,
                 label=lambda who: who[len("dcm+"):])
    print("\n#### placement at equal reconstruction: dcm+linear / best of painter, stratified, random "
          "(all four Delaunay-linear)\n")
    _ratio_table(sc, scenes, checkpoints, "dcm+linear", ("painter", "stratified", "random"), name_always=True)


def print_schedule(scene, rows):
    print(f"\n#### {scene}: where dcm's new pixels go and where its error is (shares, 8x8 block classes: "
          "smooth / untested edge / simple edge / complex)\n")
    print("| pct | stage | new px | new: 8-, 4-, 2-lines, off-grid | new: by block class | image: by block class "
          "| abs error: by block class | FLIP: by block class | abs error: 8-, 4-, 2-lines, off-grid |")
    print("|---|---|---|---|---|---|---|---|---|")
    f = lambda v: " / ".join(f"{x:.2f}" for x in v)  # noqa: E731
    for r in rows:
        print(f"| {r['pct']:g}% | {r['stage']} | {r['new']} | {f(r['grid_new'])} | {f(r['block_new'])} | "
              f"{f(r['block_pixels'])} | {f(r['block_l1'])} | {f(r['block_flip'])} | {f(r['grid_l1'])} |")
    print(f"(pixel shares of the grid classes: {f(rows[0]['grid_pixels'])})")


def print_structure(scene, res, checkpoints):
    print(f"\n#### {scene}: residual on the 8-pixel grid's lines over elsewhere (per pixel) / phase CV\n")
    print(f"| sampler | map | {_pcts(checkpoints)} |")
    print("|---|---|" + "---|" * len(checkpoints))
    for sp in STRUCTURE:
        for k, name in ((0, "abs"), (2, "FLIP"), (4, "evaluated on 8-lines / off-grid")):
            cells = [res.get((sp, c)) for c in checkpoints]
            if all(v is None for v in cells):
                continue
            print(f"| `{sp}` | {name} | " + " | ".join(f"{v[k]:.2f} / {v[k + 1]:.2f}" if v else "" for v in cells)
                  + " |")
    print("(8-lines hold 24% of the work pixels and off-grid ones 25%: a uniform placement's shares)")


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m studies.curve_diagnosis", description=__doc__.split("\n")[0])
    ap.add_argument("scenes", nargs="*", metavar="SCENE")
    ap.add_argument("--config")
    ap.add_argument("--matrix")
    ap.add_argument("-o", "--output", required=True, help="run directory (made or resumed)")
    ap.add_argument("--checkpoints", default=",".join(map(str, CHECKPOINTS)))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-run", action="store_true", help="only read RUN_DIR")
    ap.add_argument("--no-schedule", action="store_true", help="skip the schedule table (it steps dcm again)")
    a = ap.parse_args(argv)
    cps = tuple(float(c) for c in a.checkpoints.split(","))
    scenes = list(a.scenes) + (config_scenes(a.config, a.matrix) if a.config else [])
    if not a.no_run:
        if not scenes:
            ap.error("give scenes or --config/--matrix (or --no-run)")
        run(a.output, scenes=a.scenes, config=a.config, matrix=a.matrix, checkpoints=cps, jobs=a.jobs)
    sc = scores(a.output)
    labels = [scene_label(s) for s in scenes] or sorted({k[0] for k in sc})
    labels = [s for s in labels if any(k[0] == s for k in sc)]
    print_curve(sc, labels, cps)
    print_ratios(a.output, labels, cps)
    print_interpolant(sc, labels, cps)
    if not a.no_schedule:
        paths = {k: v.get("path") for k, v in read_references(a.output).items()}
        for s in labels:
            src = next((x for x in scenes if scene_label(x) == s), None) or paths.get(s) or s
            ref = load_reference(scene_source(src), progress=False)[0]
            rows = schedule(ref, cps)
            print_schedule(s, rows)
            checks = [(r["pct"], r["rel_l1"], sc.get((s, "dcm", float(r["pct"])), (math.nan,))[0]) for r in rows]
            bad = [c for c in checks if not math.isclose(c[1], c[2], rel_tol=1e-4)]
            print("(stepped again: same rel L1 as the run at every checkpoint)" if not bad else
                  f"(stepped again: rel L1 differs from the run at {bad})")
    for s in labels:
        print_structure(s, structure(a.output, s, cps), cps)


if __name__ == "__main__":
    main()

"""The ``timing`` command (full render against DCM with the live oracle) and ``equal-cost`` (relocation on a noisy stack)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from .config import nonnegative_int, positive_int

DEFAULT_TIMING_OUTPUT = Path("runs") / "timing"


def register(subparsers):
    t = subparsers.add_parser(
        "timing",
        help="wall time of a full Mitsuba render against DCM up to the end of its 4x4 blocks (live oracle)",
        description=(
            "For each scene, in one process: time a full Mitsuba render at the reference spp, then DCM on the "
            "live Mitsuba oracle rendering only the pixels it asks for at that spp, stopped at its end of 4x4 "
            "blocks; report the time ratio and DCM's relative L1 error against the full render (filtered output "
            "image); then the wall time uniform spp and adaptive-spp need to reach DCM's error. Writes DIR/timing.json "
            "and DIR/timing.csv."
        ),
    )
    t.add_argument("--scene", action="append", metavar="NAME|FILE.xml",
                   help="built-in scene or Mitsuba scene file (repeatable; default office and museum)")
    t.add_argument("--quality", default="default", metavar="ci|default|paper",
                   help="quality preset: work shape and reference spp (default 'default')")
    t.add_argument("--spp", metavar="N", help="samples per pixel of both renders (default the preset's)")
    t.add_argument("--seed", default="0", metavar="N", help="seed of the renders and of DCM (default 0)")
    t.add_argument("--stage", default="end_4x4_blocks", metavar="MARK",
                   help="DCM stage mark where the clock stops (default end_4x4_blocks)")
    t.add_argument("--sampler", default="dcm", metavar="SPEC", help="DCM spec, e.g. dcm[tc=0.1] (default dcm)")
    t.add_argument("--peer", default=None, metavar="SPEC",
                   help="adaptive-spp spec timed up to DCM's error beside uniform spp (default "
                        "adaptive-spp[min_passes=4] in passes of 16 spp)")
    t.add_argument("--no-peers", action="store_true", help="skip the uniform and adaptive-spp time-to-error runs")
    t.add_argument("-o", "--output", metavar="DIR", help=f"output folder (default {DEFAULT_TIMING_OUTPUT})")
    t.set_defaults(func=timing_command)

    e = subparsers.add_parser(
        "equal-cost",
        help="equal-cost comparison on a noisy stack: all-pixel low-spp images vs confidence relocation",
        description=(
            "Render (or load from the cache) a noisy stack of K passes of n spp for the scene, then at the same "
            "total number of samples compare the renderer's all-pixel images (mean of c passes everywhere) with "
            "samplers that relocate samples (dcm[confidence=K], stratified[confidence=auto], ...), scored against "
            "the converged reference on the filtered output image; adaptive-spp (Cycles-style adaptive "
            "sampling) runs beside them. Writes a run directory (results.csv, references.json, manifest.json, artifacts/, "
            "equal_cost_tables.md) and its error-vs-samples plots."
        ),
    )
    e.add_argument("--scene", default="bath", metavar="NAME|FILE.xml", help="scene (default bath)")
    e.add_argument("--quality", default="default", metavar="ci|default|paper", help="quality preset (default 'default')")
    e.add_argument("--passes", default="8", metavar="K", help="independent passes in the stack (default 8)")
    e.add_argument("--spp-per-pass", default="4", metavar="N", help="samples per pixel of each pass (default 4)")
    e.add_argument("--reference-spp", metavar="N", help="spp of the converged reference (default the preset's)")
    e.add_argument("--sampler", action="append", metavar="SPEC",
                   help="contestant, e.g. dcm[confidence=8] or adaptive-spp (repeatable; default dcm and stratified "
                        "at confidence=K and confidence=auto, and adaptive-spp)")
    e.add_argument("--budgets", metavar="B,...",
                   help="sample budgets in passes over every pixel, each in (0, K] (default 0.25,0.5,1,2,4,...,K)")
    e.add_argument("--seeds", default="1", metavar="N", help="sampler seeds 0..N-1 (default 1)")
    e.add_argument("-o", "--output", metavar="DIR", help="run directory (default runs/equal-cost-SCENE)")
    e.add_argument("--report", action="store_true", help="also write DIR/report.html")
    e.set_defaults(func=equal_cost_command)




def _scene_arg(text, quality):
    from .runner import resolve_scene

    src = resolve_scene(text, quality=quality)
    if src.kind == "exr":
        raise ValueError(f"scene {text!r}: a reference EXR cannot be re-rendered; give a built-in name or a .xml file")
    return src.value


def timing_command(args):
    from oracle.rendering.scenes import resolve_quality

    from . import registry
    from .timing import TARGET_RATIO, TARGET_REL_L1, time_scene, write_timing

    resolve_quality(args.quality)
    spp = None if args.spp is None else positive_int(args.spp, "--spp")
    seed = nonnegative_int(args.seed, "--seed")
    registry.parse_spec(args.sampler)
    from .timing_peers import DEFAULT_PEER

    peer = args.peer or DEFAULT_PEER
    if registry.parse_spec(peer).sampler != "adaptive-spp":
        raise ValueError(f"--peer: expected an adaptive-spp spec, got {peer!r}")
    scenes = [_scene_arg(s, args.quality) for s in (args.scene or ["office", "museum"])]
    out = Path(args.output) if args.output else DEFAULT_TIMING_OUTPUT
    results = []
    for scene in scenes:
        results.append(time_scene(scene, quality=args.quality, spp=spp, seed=seed, stage=args.stage,
                                  sampler=args.sampler, peers=not args.no_peers, peer=peer, progress=True))
        # Written after every scene, so an interrupted run keeps what it measured.
        paths = write_timing(results, out, command=shlex.join(["dcm-bench", *sys.argv[1:]]))
    print(f"{'scene':<10} {'full_s':>8} {'dcm_s':>8} {'ratio':>7} {'pixels':>7} {'rel_l1':>8}  target "
          f"(ratio <= 1/{1 / TARGET_RATIO:g}, rel L1 <= {TARGET_REL_L1:g})")
    for r in results:
        mark = "met" if r["meets_target"] else "not met"
        if not r["reached"]:
            mark += f" ({r['stage']} never reached)"
        frac = f"1/{1 / r['ratio']:.1f}" if r["ratio"] > 0 else "-"
        print(f"{r['scene']:<10} {r['full_s']:8.2f} {r['dcm_s']:8.2f} {r['ratio']:7.3f} {r['evaluated_pct']:6.1f}% "
              f"{r['rel_l1']:8.4f}  {mark}  ({frac}; load average {r['load_before']:.1f})")
    if not args.no_peers:
        print(f"time to reach DCM's rel L1: {'scene':<10} {'dcm_s':>8} {'uniform_s':>10} {'spp':>5} "
              f"{'adaptive_s':>11} {'mean spp':>8} {'threshold':>9} (earlier tries)")
        for r in results:
            u = f"{r['uniform_s']:10.2f}" + ("" if r["uniform_reached"] else "+")
            a = f"{r['adaptive_s']:11.2f}" + ("" if r["adaptive_reached"] else "+")
            print(f"{'':27}{r['scene']:<10} {r['dcm_s']:8.2f} {u} {r['uniform_spp']:5d} {a} "
                  f"{r['adaptive_mean_spp']:8.1f} {r['adaptive_threshold']:9.4g} ({r['adaptive_tries'] - 1}: "
                  f"{r['adaptive_tries_s']:.2f} s)")
        print("(+: the target was not reached; the time is that of the whole run)")
    for p in paths:
        print(p)
    return 0


def _budgets(text):
    try:
        return [float(b) for b in str(text).split(",") if b.strip()]
    except ValueError:
        raise ValueError(f"--budgets: expected comma-separated numbers of passes, got {text!r}") from None


def equal_cost_command(args):
    from oracle.rendering.scenes import resolve_quality

    from . import plots
    from .equal_cost import (check_budgets, check_relocation_specs, default_samplers, equal_cost_figures, get_stack,
                             run_equal_cost, summarize)
    from .runner import reference_floor

    resolve_quality(args.quality)
    K = positive_int(args.passes, "--passes")
    n = positive_int(args.spp_per_pass, "--spp-per-pass")
    ref_spp = None if args.reference_spp is None else positive_int(args.reference_spp, "--reference-spp")
    n_seeds = positive_int(args.seeds, "--seeds")
    samplers = args.sampler or default_samplers(K)
    # Bad specs and confidences beyond K fail here, before anything renders.
    check_relocation_specs(samplers, K)
    budgets = None if args.budgets is None else check_budgets(_budgets(args.budgets), K)
    scene = _scene_arg(args.scene, args.quality)
    label = Path(scene).stem if str(scene).lower().endswith(".xml") else str(scene)
    out = Path(args.output) if args.output else Path("runs") / f"equal-cost-{label}"

    stack, path = get_stack(scene, quality=args.quality, passes=K, spp_per_pass=n, reference_spp=ref_spp)
    floor = None
    scale = int(resolve_quality(args.quality)["scale"])
    try:
        from oracle.rendering.render import get_reference

        ref, _ = get_reference(scene, quality=args.quality, spp=stack.meta.get("reference_spp"), progress=False)
        if ref.radiance.shape == stack.reference.shape:
            floor = reference_floor(ref, scale=scale)
    except (OSError, ValueError):
        floor = None
    rows = run_equal_cost(stack, out, scene=label, samplers=samplers, budgets=budgets, seeds=range(n_seeds),
                          quality=args.quality, scale=scale, stack_path=path, floor=floor,
                          command=shlex.join(["dcm-bench", *sys.argv[1:]]), progress=True)
    words = {"relocation": "relocation wins", "all-pixel": "all-pixel wins", "tie": "tie"}
    for metric in ("rel_l1", "relmse", "flip"):
        for line in summarize(rows, metric=metric):
            reloc = (f"best relocation {line['best']} {line['best_value']:.4f}: {words[line['verdict']]}"
                     if line["best"] else "no relocation contestant")
            print(f"{metric} at {line['n_samples']} samples: {line['allpixel_spec']} {line['allpixel']:.4f}, {reloc}"
                  + (f"; {line['peer']} {line['peer_value']:.4f}" if line["peer"] else ""))
    from .equal_cost_table import write_tables

    write_tables(out)
    print(out / "equal_cost_tables.md")
    for p in equal_cost_figures(out) + plots.plot_run(out, x="n_samples", log=True,
                                                      metrics=["rel_l1", "rel_l2", "relmse", "flip"]):
        print(p)
    if args.report:
        from .report import write_report

        print(write_report(out))
    return 0

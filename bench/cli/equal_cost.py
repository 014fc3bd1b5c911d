"""``dcm-bench equal-cost``: all-pixel low-spp images against confidence relocation on a noisy stack."""

from __future__ import annotations

from pathlib import Path

from oracle.rendering.scenes import resolve_quality

from bench.cli import invoked_command
from bench.cost.equal_cost import (
    check_budgets,
    check_denoisers,
    check_relocation_specs,
    default_samplers,
    parse_budgets,
    run_scene,
)
from bench.run.config import positive_int
from bench.run.sources import rerenderable_scene


def register(subparsers):
    e = subparsers.add_parser(
        "equal-cost",
        help="equal-cost comparison on a noisy stack: all-pixel low-spp images vs confidence relocation",
        description=(
            "Render (or load from the cache) a noisy stack of K passes of n spp for the scene, then at the same "
            "total number of samples compare the renderer's all-pixel images (mean of c passes everywhere) with "
            "samplers that relocate samples (dcm[confidence=K], stratified[confidence=auto], ...), scored against "
            "the converged reference on the filtered output image; adaptive-spp (Cycles-style adaptive "
            "sampling) runs beside them. Writes a run directory (results.csv, references.json, manifest.json, "
            "artifacts/, equal_cost_tables.md) and its error-vs-samples plots."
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
    e.add_argument("--denoise", action="append", metavar="NAME[...]",
                   help="denoiser after the renderer's images and every contestant, e.g. oidn or "
                        "oidn[aux=albedo+normal] (repeatable): adds allpixel[c=k]+NAME and SPEC+NAME rows")
    e.add_argument("--budgets", metavar="B,...",
                   help="sample budgets in passes over every pixel, each in (0, K] (default 0.25,0.5,1,2,4,...,K)")
    e.add_argument("--seeds", default="1", metavar="N", help="sampler seeds 0..N-1 (default 1)")
    e.add_argument("-o", "--output", metavar="DIR", help="run directory (default runs/equal-cost-SCENE)")
    e.add_argument("--report", action="store_true", help="also write DIR/report.html")
    e.set_defaults(func=equal_cost_command)


def equal_cost_command(args):
    resolve_quality(args.quality)
    K = positive_int(args.passes, "--passes")
    n = positive_int(args.spp_per_pass, "--spp-per-pass")
    ref_spp = None if args.reference_spp is None else positive_int(args.reference_spp, "--reference-spp")
    n_seeds = positive_int(args.seeds, "--seeds")
    samplers = args.sampler or default_samplers(K)
    # Bad specs and confidences beyond K fail here, before anything renders.
    check_relocation_specs(samplers, K)
    # An unknown or uninstalled denoiser is refused here too, listing the valid ones.
    denoise = [text for _, _, text in check_denoisers(args.denoise or ())]
    budgets = None if args.budgets is None else check_budgets(parse_budgets(args.budgets), K)
    scene = rerenderable_scene(args.scene, quality=args.quality)
    label = Path(scene).stem if str(scene).lower().endswith(".xml") else str(scene)
    out = Path(args.output) if args.output else Path("runs") / f"equal-cost-{label}"
    lines, paths = run_scene(scene, out, label=label, quality=args.quality, passes=K, spp_per_pass=n,
                             reference_spp=ref_spp, samplers=samplers, budgets=budgets, seeds=range(n_seeds),
                             report=args.report, command=invoked_command(), denoise=denoise)
    for line in lines:
        print(line)
    for p in paths:
        print(p)
    return 0

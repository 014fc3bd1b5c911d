"""How much of each sampler's relative L1 error comes from the brightest pixels of the reference.

Run: ``python -m studies.bright_share RUN_DIR --scene NAME [--checkpoint 6] [--top 1]
[--by luminance|gradient] [--format text|markdown]``, on a run directory that kept its artifacts (any
``dcm-bench run``).

Relative L1 is ``sum|F - A| / sum|F|`` over the linear output image. Its
numerator is split by the reference's Rec. 709 luminance: the ``top``
percent brightest pixels of ``F`` (lamps, emitters, highlights, the sun in a
photograph) against the rest. The report gives, per sampler, its rel L1, the
share of its numerator in the bright pixels, and the rel L1 over the other
pixels alone (both sums restricted to them), so a reader sees whether a rel L1
win is a win on the picture or on a few very bright pixels.

``--by gradient`` ranks pixels by the gradient magnitude of the reference's
log luminance instead (edges and texture, whatever their brightness), to see
whether a sampler's error sits on edges or in smooth regions.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from oracle.errors import ConfigError

from bench.measure.tonemap import luminance
from bench.store import rundir

__all__ = ["bright_share", "main"]


def _ranking(ref, by):
    y = luminance(ref)
    if by == "luminance":
        return y
    if by == "gradient":
        logy = np.log(np.maximum(y, 1e-6 * max(float(y.max()), 1e-30)))
        gr, gc = np.gradient(logy)
        return np.hypot(gr, gc)
    raise ConfigError(f"by: expected 'luminance' or 'gradient', got {by!r}")


def bright_share(reference, approximations, *, top=1.0, by="luminance"):
    """Split each approximation's rel L1 numerator between the brightest ``top`` % of reference pixels and the rest.

    Parameters
    ----------
    reference : (M, N, 3) ndarray
        Linear radiance.
    approximations : dict of str to (M, N, 3) ndarray
    top : float, optional
        Percentage of pixels, by reference luminance, counted as bright.
    by : {"luminance", "gradient"}, optional
        What ranks the pixels: the reference's luminance, or the gradient
        magnitude of its log luminance.

    Returns
    -------
    result : dict
        ``bright_pixels`` (count), ``reference_share`` (fraction of ``sum|F|``
        in them) and ``samplers``: name -> ``rel_l1``, ``bright_share``
        (fraction of ``sum|F - A|`` in them), ``rel_l1_rest`` (rel L1 over the
        other pixels only).
    """
    if not 0 < top < 100:
        raise ConfigError(f"top: expected a percentage in (0, 100), got {top!r}")
    ref = np.asarray(reference, dtype=np.float64)
    y = _ranking(ref, by)
    n = max(1, int(round(top / 100 * y.size)))
    bright = np.zeros(y.size, bool)
    bright[np.argsort(y, axis=None, kind="stable")[-n:]] = True
    bright = bright.reshape(y.shape)
    ref_abs = np.abs(ref).sum(axis=-1)
    out = {"bright_pixels": n, "reference_share": float(ref_abs[bright].sum() / ref_abs.sum()), "samplers": {}}
    for name, approx in approximations.items():
        err = np.abs(ref - np.asarray(approx, dtype=np.float64)).sum(axis=-1)
        out["samplers"][name] = {
            "rel_l1": float(err.sum() / ref_abs.sum()),
            "bright_share": float(err[bright].sum() / err.sum()) if err.sum() > 0 else 0.0,
            "rel_l1_rest": float(err[~bright].sum() / ref_abs[~bright].sum()),
        }
    return out


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m studies.bright_share", description=__doc__.split("\n")[0])
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--scene", required=True)
    p.add_argument("--checkpoint", type=float, default=6.0)
    p.add_argument("--top", type=float, default=1.0, help="percentage of brightest reference pixels (default 1)")
    p.add_argument("--by", choices=("luminance", "gradient"), default="luminance",
                   help="rank pixels by reference luminance (default) or by its log-luminance gradient")
    p.add_argument("--format", choices=("text", "markdown"), default="text")
    args = p.parse_args(argv)
    try:
        ref = rundir.load_reference(args.run_dir, args.scene)
        found = rundir.checkpoint_images(args.run_dir, args.scene, args.checkpoint)
        res = bright_share(ref, {f["sampler"]: f["out"] for f in found}, top=args.top, by=args.by)
    except (ConfigError, ValueError) as exc:
        print(f"bright_share: error: {exc}", file=sys.stderr)
        return 2
    which = "brightest" if args.by == "luminance" else "highest-gradient"
    print(f"{args.scene} at {args.checkpoint:g}%: the {which} {args.top:g}% of reference pixels "
          f"({res['bright_pixels']} of the output image) hold {100 * res['reference_share']:.1f}% of sum|F|")
    head = ("sampler", "rel L1", f"share of the error in the top {args.top:g}%", "rel L1 without them")
    table = [head] + [(s, f"{v['rel_l1']:.4f}", f"{100 * v['bright_share']:.1f}%", f"{v['rel_l1_rest']:.4f}")
                      for s, v in res["samplers"].items()]
    if args.format == "markdown":
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for row in table[1:]:
            print("| " + " | ".join(row) + " |")
    else:
        widths = [max(len(r[i]) for r in table) for i in range(len(head))]
        for row in table:
            print("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

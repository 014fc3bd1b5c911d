"""The equal-cost table: every contestant's error at every budget, beside the all-pixel image and the noise floor.

One row per budget (in passes over every pixel), one column per contestant:
``allpixel`` (the renderer's uniform image, at whole-pass budgets), the
production peer ``adaptive-spp`` and the relocation samplers
(``dcm[confidence=...]``, ``stratified[confidence=...]``), each denoised one
(``allpixel+oidn``, ``dcm[confidence=8]+oidn``) right after its undenoised
one; the value is the mean over seeds. The best value of a row is marked in bold.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np

from oracle.errors import DcmBenchError
from oracle.io.files import atomic_write_text

from bench.measure.metrics import HIGHER_IS_BETTER
from bench.run.registry import SamplerSpec, parse_spec
from bench.store.results import ok_rows, read_results
from bench.store.rundir import read_references

__all__ = ["ALLPIXEL", "PEERS", "allpixel_column", "is_denoised", "cost_table", "format_table", "write_tables"]

# The renderer's own uniform image, at whole-pass budgets: the baseline column of every table.
ALLPIXEL = "allpixel"
# Renderer-side peers: every pixel rendered, not relocation (equal_cost.summarize() keeps them apart).
PEERS = ("adaptive-spp", "uniform-spp", "dcm-spp")


def allpixel_column(name):
    """Table column of an all-pixel row (``allpixel[c=4]+oidn`` -> ``allpixel+oidn``); None for other contestants."""
    name = str(name)
    if not name.startswith(ALLPIXEL + "["):
        return None
    return ALLPIXEL + name[name.index("]") + 1:]


@functools.lru_cache(maxsize=None)
def is_denoised(name):
    """Whether a row's spec text ends in a denoiser (``dcm[confidence=8]+oidn``, ``allpixel[c=2]+nlmeans``)."""
    col = allpixel_column(name)
    if col is not None:
        return col != ALLPIXEL
    try:
        return parse_spec(str(name)).denoiser is not None
    except DcmBenchError:  # a spec of a plugin no longer installed: not one of ours to classify
        return False


def _order(name):
    """Sort key of a table column: peers, DCM, the others; each denoised column right after its source's."""
    base = str(name).split("[")[0]
    if str(name).startswith(ALLPIXEL + "+"):  # allpixel+oidn: right after allpixel, which comes first
        return (-1, str(name), 1, str(name))
    if is_denoised(name):
        s = parse_spec(str(name))
        source = SamplerSpec(s.sampler, s.params, s.reconstructor, s.recon_params)
        return _order(str(source))[:2] + (1, str(name))
    return (0 if base in PEERS else 1 if base == "dcm" else 2, str(name), 0, "")


def cost_table(rows, *, metric):
    """Errors at equal cost.

    Parameters
    ----------
    rows : list of dict
        Rows of :func:`bench.cost.equal_cost.run_equal_cost` or read back from results.csv.
    metric : str

    Returns
    -------
    budgets : list of float
        In passes (``checkpoint_pct`` times K / 100), ascending.
    columns : list of str
        ``"allpixel"`` first, then the peers, DCM and the others.
    values : dict of (float, str) to float
        Mean over seeds; missing where a contestant has no row at a budget.
    samples : dict of float to int
        Samples of each budget (the all-pixel image's, else the most any contestant spent).
    """
    ok = ok_rows(rows)
    K = None
    for r in ok:
        name = str(r["sampler"])
        if name.startswith(ALLPIXEL + "["):
            c = json.loads(r["params"]).get("c") if isinstance(r.get("params"), str) else None
            if c:
                K = 100.0 * int(c) / float(r["checkpoint_pct"])
                break
    vals, samples = {}, {}
    for r in ok:
        pct = float(r["checkpoint_pct"])
        b = round(pct * K / 100.0, 6) if K else pct
        name = str(r["sampler"])
        col = allpixel_column(name) or name
        vals.setdefault((b, col), []).append(float(r[metric]))
        n = int(float(r["n_samples"]))
        samples[b] = n if col == ALLPIXEL else max(samples.get(b, 0), n)
    values = {k: float(np.mean(v)) for k, v in vals.items()}
    budgets = sorted({b for b, _ in values})
    others = sorted({c for _, c in values if c != ALLPIXEL}, key=_order)
    return budgets, [ALLPIXEL] + others, values, samples


def format_table(rows, *, metric, floor=None, lower_is_better=True):
    """Markdown table of :func:`cost_table`, the best value of each row in bold, the noise floor below."""
    budgets, columns, values, samples = cost_table(rows, metric=metric)
    head = "| budget (passes) | samples | " + " | ".join(columns) + " |"
    out = [head, "|" + "---|" * (len(columns) + 2)]
    for b in budgets:
        cells = [values.get((b, c), math.nan) for c in columns]
        finite = [v for v in cells if math.isfinite(v)]
        best = (min(finite) if lower_is_better else max(finite)) if finite else math.nan
        txt = []
        for v in cells:
            if not math.isfinite(v):
                txt.append("-")
            else:
                txt.append(f"**{v:.4g}**" if v == best else f"{v:.4g}")
        out.append(f"| {b:g} | {samples.get(b, 0) / 1e6:.3g} M | " + " | ".join(txt) + " |")
    if floor is not None and floor.get(metric) is not None:
        out.append(f"\nnoise floor of the converged reference ({metric}): {float(floor[metric]):.4g}")
    return "\n".join(out)


def write_tables(run_dir, *, metrics=("rel_l1", "relmse", "flip")):
    """Write ``RUN_DIR/equal_cost_tables.md`` (one table per scene and metric) and return its text."""
    run_dir = Path(run_dir)
    rows = read_results(run_dir)
    refs = read_references(run_dir)
    parts = []
    for scene in sorted({r["scene"] for r in rows}):
        mine = [r for r in rows if r["scene"] == scene]
        floor = (refs.get(scene) or {}).get("floor") or None
        for m in metrics:
            parts.append(f"### {scene}: {m} at equal cost\n\n"
                         + format_table(mine, metric=m, floor=floor,
                                        lower_is_better=m not in HIGHER_IS_BETTER))
    text = "\n\n".join(parts) + "\n"
    atomic_write_text(run_dir / "equal_cost_tables.md", text)
    return text

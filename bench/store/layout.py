"""Where a run directory keeps each of its files; the one place that knows the layout.

::

    DIR/results.csv                 tidy rows (see bench.store.results.COLUMNS)
    DIR/manifest.json               versions, command line, seeds, git revision, reference hashes
    DIR/references.json             per scene: path, sha256, work_shape, meta, floor {metric: value}
    DIR/.lock                       writer lock (fcntl.flock) held while rows are appended
    DIR/artifacts/SCENE/reference.npz        out (h, w, 3) float32 filtered reference, work_shape
    DIR/artifacts/SCENE/RUN_ID/PCT.npz       out (h, w, 3) float32 filtered approximation,
                                             mask (H, W) bool evaluated pixels (packed), work_shape
    DIR/artifacts/SCENE/RUN_ID/stages.json   stage marks of that run (evaluated pixels per stage)
    DIR/plots/                      PNG and SVG figures
    DIR/report.html                 self-contained HTML report
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["RunLayout", "run_id", "slug"]

_UNSAFE = re.compile(r"[^A-Za-z0-9_.=,+\-]")


def slug(text):
    """A file-name-safe version of a scene or sampler spec."""
    return _UNSAFE.sub("_", str(text)).strip("_") or "_"


def run_id(sampler_spec, seed):
    """Identifier of one (sampler spec, seed) run inside a scene."""
    return f"{slug(sampler_spec)}__s{int(seed)}"


class RunLayout:
    """Paths inside one run directory."""

    def __init__(self, root):
        self.root = Path(root)

    @property
    def results(self):
        return self.root / "results.csv"

    @property
    def manifest(self):
        return self.root / "manifest.json"

    @property
    def references(self):
        return self.root / "references.json"

    @property
    def plots(self):
        return self.root / "plots"

    @property
    def report(self):
        return self.root / "report.html"

    def scene_dir(self, scene):
        return self.root / "artifacts" / slug(scene)

    def reference_npz(self, scene):
        return self.scene_dir(scene) / "reference.npz"

    def run_dir(self, scene, sampler_spec, seed):
        return self.scene_dir(scene) / run_id(sampler_spec, seed)

    def checkpoint_npz(self, scene, sampler_spec, seed, pct):
        return self.run_dir(scene, sampler_spec, seed) / f"{float(pct):g}.npz"

    def stages_json(self, scene, sampler_spec, seed):
        return self.run_dir(scene, sampler_spec, seed) / "stages.json"

"""A small synthetic run directory in the layout the runner writes (bench/store/layout.py), for plot and report tests.

The approximations are the reference plus noise that shrinks as more pixels are
evaluated, so every metric column is consistent with the stored artifacts, and
``dcm`` is built to be better than the others by a known factor.
"""

from __future__ import annotations

import csv
import json

import numpy as np

from bench.store.layout import RunLayout

COLUMNS = (
    "scene", "sampler", "params", "seed", "checkpoint_pct", "evaluated_pct", "n_evaluated", "n_requests",
    "n_samples", "rel_l1", "rel_l2", "relmse", "psnr", "ssim", "flip", "de2000", "rel_l1_work", "rel_l2_work",
    "sampler_s", "reconstruct_s", "oracle_s", "wall_s", "stage", "quality", "work_height", "work_width", "notes",
    "status", "error",
)

# Error scale of each sampler relative to random; dcm is the best by construction.
QUALITY = {"dcm": 0.25, "stratified": 0.6, "random": 1.0, "random+linear": 0.8}


def reference_image(shape):
    """A smooth gradient with a bright disk: (h, w, 3) float32 radiance."""
    h, w = shape
    r, c = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.stack([0.2 + 0.6 * c / w, 0.3 + 0.4 * r / h, np.full_like(r, 0.25)], axis=-1)
    disk = (r - 0.45 * h) ** 2 + (c - 0.6 * w) ** 2 < (0.22 * min(h, w)) ** 2
    img[disk] = (2.0, 1.6, 0.8)
    return img.astype(np.float32)


def make_fake_run(root, *, scenes=("tiny",), samplers=("dcm", "stratified", "random"), seeds=2,
                  checkpoints=(2, 6, 10, 50), work_shape=(48, 72), error_rows=0, seed=0):
    """Write a run directory under ``root`` and return its :class:`RunLayout`.

    ``error_rows`` failed rows (status "error") are appended for the last sampler.
    """
    rng = np.random.default_rng(seed)
    lay = RunLayout(root)
    lay.root.mkdir(parents=True, exist_ok=True)
    big_h, big_w = work_shape
    out_shape = (big_h // 3, big_w // 3)
    n_pix = big_h * big_w
    rows, refs = [], {}
    for scene in scenes:
        ref = reference_image(out_shape)
        lay.scene_dir(scene).mkdir(parents=True, exist_ok=True)
        np.savez(lay.reference_npz(scene), out=ref, work_shape=np.array(work_shape))
        refs[scene] = {
            "path": f"cache/{scene}.exr", "sha256": "0" * 64, "work_shape": list(work_shape), "meta": {"spp": 16},
            "floor": {"rel_l1": 0.004, "rel_l2": 0.006, "relmse": 1e-4, "psnr": 52.0, "ssim": 0.999,
                      "flip": 0.002, "de2000": 0.05},
        }
        for sampler in samplers:
            for s in range(seeds):
                run = lay.run_dir(scene, sampler, s)
                run.mkdir(parents=True, exist_ok=True)
                order = rng.permutation(n_pix)
                t = 0.0
                for pct in checkpoints:
                    n = int(round(pct / 100 * n_pix))
                    mask = np.zeros(n_pix, bool)
                    mask[order[:n]] = True
                    scale = QUALITY.get(sampler, 1.0) * (1.0 + 0.1 * s) * 0.5 / np.sqrt(pct)
                    approx = (ref + scale * rng.standard_normal(ref.shape).astype(np.float32)).astype(np.float32)
                    np.savez(lay.checkpoint_npz(scene, sampler, s, pct), out=approx,
                             mask=np.packbits(mask), work_shape=np.array(work_shape))
                    diff = approx - ref
                    rel_l1 = float(np.abs(diff).sum() / np.abs(ref).sum())
                    rel_l2 = float(np.sqrt((diff ** 2).sum() / (ref ** 2).sum()))
                    mse = float((diff ** 2).mean())
                    t += 0.01 * pct
                    rows.append({
                        "scene": scene, "sampler": sampler, "params": "{}", "seed": s, "checkpoint_pct": pct,
                        "evaluated_pct": 100.0 * n / n_pix, "n_evaluated": n, "n_requests": n + 3, "n_samples": 4 * n,
                        "rel_l1": rel_l1, "rel_l2": rel_l2, "relmse": mse / 0.01, "psnr": -10 * np.log10(mse),
                        "ssim": 1.0 - rel_l2, "flip": 0.5 * rel_l1, "de2000": 10 * rel_l1,
                        "rel_l1_work": rel_l1, "rel_l2_work": rel_l2, "sampler_s": 0.3 * t, "reconstruct_s": 0.1 * t,
                        "oracle_s": 0.6 * t, "wall_s": t, "stage": "", "quality": "ci",
                        "work_height": big_h, "work_width": big_w, "notes": "", "status": "ok", "error": "",
                    })
                if sampler == "stratified":
                    (run / "stages.json").write_text(json.dumps({"levels_done": int(0.05 * n_pix)}))
                if sampler == "dcm":
                    marks = {"end_subdivision": int(0.015 * n_pix), "end_8x8_boundaries": int(0.04 * n_pix),
                             "end_4x4_blocks": int(0.08 * n_pix)}
                    (run / "stages.json").write_text(json.dumps(marks))
    for k in range(error_rows):
        rows.append({c: "" for c in COLUMNS} | {
            "scene": scenes[0], "sampler": samplers[-1], "seed": seeds + k, "checkpoint_pct": checkpoints[0],
            "status": "error", "error": "ValueError: synthetic failure", "params": "{}"})
    with open(lay.results, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    lay.references.write_text(json.dumps(refs))
    lay.manifest.write_text(json.dumps({"toolkit": "0.1.0", "command": "dcm-bench run (synthetic)",
                                        "seeds": list(range(seeds))}))
    return lay

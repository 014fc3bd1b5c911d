"""Rasterized ids and lines checked against the ray tracer, and lines for shapes pyrender cannot draw.

Two figures say how far the rasterized layers can be trusted:

* **id agreement**: the share of pixels where pyrender's object id equals the
  id of the ray cast through the pixel centre (pixels showing a ray-traced
  object are left out: their ids are the ray tracer's by construction);
* **lines on discontinuities**: the share of line pixels that lie on an id
  or depth discontinuity of the ray-traced buffers (the pixel differs from a
  4-neighbour in id, or the depth jumps by the rule of
  :func:`oracle.rendering.lines.lines_from_buffers`). Creases inside one
  object are neither, so the share with creases (ray-traced normals turning
  by more than the crease angle) is given too.
"""

from __future__ import annotations

import numpy as np

from .lines import _depth_jump, lines_from_buffers, rasterize

__all__ = ["discontinuities", "scene_lines", "agreement"]


def _pairs(a, axis):
    a_t = np.moveaxis(a, axis, 0)
    return a_t[:-1], a_t[1:]


def discontinuities(ids, depth, normal=None, *, crease_deg=30.0, ratio=4.0, rel=0.01):
    """Pixels on either side of an id or depth discontinuity, and of a normal crease.

    Parameters
    ----------
    ids : (H, W) int ndarray
        0 = background.
    depth : (H, W) float ndarray
        0 or inf for background.
    normal : (H, W, 3) float ndarray, optional
    crease_deg, ratio, rel : float

    Returns
    -------
    id_or_depth : (H, W) bool ndarray
    crease : (H, W) bool ndarray
        All False without ``normal``.
    """
    ids = np.asarray(ids)
    z = np.where(ids > 0, np.asarray(depth, np.float64), np.inf)
    disc = np.zeros(ids.shape, bool)
    crease = np.zeros(ids.shape, bool)
    cos_t = np.cos(np.radians(crease_deg))
    for axis in (0, 1):
        ip, iq = _pairs(ids, axis)
        zp, zq = _pairs(z, axis)
        zpad = np.concatenate([np.moveaxis(z, axis, 0)[:1] * np.nan, np.moveaxis(z, axis, 0),
                               np.moveaxis(z, axis, 0)[-1:] * np.nan], axis=0)
        jump = (ip != iq) | ((ip == iq) & (ip > 0) & _depth_jump(zp, zq, zpad[:-3], zpad[3:], ratio=ratio, rel=rel))
        d_t = np.moveaxis(disc, axis, 0)
        d_t[:-1] |= jump
        d_t[1:] |= jump
        if normal is not None:
            n_p, n_q = _pairs(np.asarray(normal, np.float64), axis)
            turn = (ip == iq) & (ip > 0) & (np.sum(n_p * n_q, axis=-1) < cos_t)
            c_t = np.moveaxis(crease, axis, 0)
            c_t[:-1] |= turn
            c_t[1:] |= turn
    return disc, crease


def scene_lines(desc, work_shape, rt_ids=None, rt_depth=None, *, crease_deg=30.0):
    """Line buffer and rasterized ids of ``desc``, with ray-traced objects filled in from the ray tracer.

    Parameters
    ----------
    desc : SceneDesc
    work_shape : (2,) tuple of int
    rt_ids, rt_depth : (H, W) ndarray, optional
        Ray-cast ids and depth at pixel centres; needed when ``desc.fallback``
        is not empty.

    Returns
    -------
    lines : (H, W) bool ndarray
    raster_ids : (H, W) uint32 ndarray
        pyrender's ids (ray-traced objects are absent from them).
    """
    patches, ids, depth = rasterize(desc, work_shape, crease_deg=crease_deg)
    lines = lines_from_buffers(patches, depth)
    fb = tuple(getattr(desc, "fallback", ()) or ())
    if not fb:
        return lines, ids
    if rt_ids is None or rt_depth is None:
        raise ValueError(f"scene {desc.name!r} has ray-traced objects: pass the ray-cast ids and depth")
    fb_ids = np.asarray(fb, np.int64) + 1
    on_fb = np.isin(rt_ids, fb_ids)
    near_fb = on_fb.copy()
    near_fb[1:] |= on_fb[:-1]
    near_fb[:-1] |= on_fb[1:]
    near_fb[:, 1:] |= on_fb[:, :-1]
    near_fb[:, :-1] |= on_fb[:, 1:]
    rt_lines = lines_from_buffers(np.asarray(rt_ids, np.int64), np.where(rt_ids > 0, rt_depth, np.inf))
    # pyrender drew what lies behind a ray-traced object: its lines there are hidden in truth.
    return (lines & ~on_fb) | (rt_lines & near_fb), ids


def agreement(raster_ids, rt_ids, lines, rt_depth, rt_normal=None, *, fallback=(), crease_deg=30.0):
    """The two agreement figures of a reference.

    Parameters
    ----------
    raster_ids, rt_ids : (H, W) int ndarray
    lines : (H, W) bool ndarray
    rt_depth : (H, W) float ndarray
    rt_normal : (H, W, 3) float ndarray, optional
    fallback : sequence of int
        0-based object indices whose ids come from the ray tracer.

    Returns
    -------
    dict
        ``id_agreement`` (share of compared pixels), ``id_pixels`` (how many
        were compared), ``lines_on_discontinuity`` and
        ``lines_on_discontinuity_or_crease`` (shares of line pixels, None
        without lines), ``line_pixels``.
    """
    rt_ids = np.asarray(rt_ids)
    keep = ~np.isin(rt_ids, np.asarray(fallback, np.int64) + 1) if len(fallback) else np.ones(rt_ids.shape, bool)
    n = int(keep.sum())
    id_share = float(np.mean(np.asarray(raster_ids)[keep] == rt_ids[keep])) if n else 1.0
    disc, crease = discontinuities(rt_ids, rt_depth, rt_normal, crease_deg=crease_deg)
    lines = np.asarray(lines, bool)
    m = int(lines.sum())
    return {
        "id_agreement": id_share,
        "id_pixels": n,
        "lines_on_discontinuity": float(np.mean(disc[lines])) if m else None,
        "lines_on_discontinuity_or_crease": float(np.mean((disc | crease)[lines])) if m else None,
        "line_pixels": m,
    }

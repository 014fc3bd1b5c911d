"""Synthetic test images with known answers, shared by the test modules as fixtures.

Each fixture returns its builder, so a test builds the images it needs at
the shapes it needs: ``def test_x(scene_like): ref = scene_like((20, 24))``.
"""

from __future__ import annotations

import numpy as np
import pytest

from oracle import Reference


def make_scene_like(shape=(37, 53), *, with_ids=True, with_lines=True, seed=0):
    """A small reference with known structure: smooth background, a bright rectangle, a darker disc.

    Parameters
    ----------
    shape : tuple of int, optional
        ``(H, W)``.
    with_ids : bool, optional
        Attach the id buffer: 1 for the background, 2 for the rectangle, 3 for the disc.
    with_lines : bool, optional
        Attach the line buffer: ``True`` on both sides of every change of id.
    seed : int, optional
        Seed of the 1 % multiplicative noise on the radiance.

    Returns
    -------
    Reference
        Radiance (H, W, 3) float32: background ``(0.2 + 0.3 c / W, 0.25 + 0.2 r / H, 0.3)``,
        the rectangle rows ``[0.2 H, 0.6 H)``, columns ``[0.15 W, 0.5 W)`` at ``(2.0, 1.6, 1.2)``
        (HDR), the disc centred at ``(0.65 H, 0.7 W)`` of radius ``0.22 min(H, W)`` at
        ``(0.05, 0.08, 0.3)``, then all of it times ``1 + 0.01 N(0, 1)``.
        Meta ``{"scene": "synthetic", "spp": 1}``.
    """
    H, W = shape
    r, c = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.empty((H, W, 3), np.float32)
    img[..., 0] = 0.2 + 0.3 * c / W
    img[..., 1] = 0.25 + 0.2 * r / H
    img[..., 2] = 0.3
    ids = np.ones((H, W), np.uint32)
    rect = (r >= H * 0.2) & (r < H * 0.6) & (c >= W * 0.15) & (c < W * 0.5)
    img[rect] = [2.0, 1.6, 1.2]
    ids[rect] = 2
    disc = (r - H * 0.65) ** 2 + (c - W * 0.7) ** 2 < (min(H, W) * 0.22) ** 2
    img[disc] = [0.05, 0.08, 0.3]
    ids[disc] = 3
    rng = np.random.default_rng(seed)
    img *= 1 + 0.01 * rng.standard_normal(img.shape).astype(np.float32)
    lines = None
    if with_lines:
        lines = np.zeros((H, W), bool)
        lines[:, 1:] |= ids[:, 1:] != ids[:, :-1]
        lines[1:, :] |= ids[1:, :] != ids[:-1, :]
    return Reference(img, ids=ids if with_ids else None, lines=lines, meta={"scene": "synthetic", "spp": 1})


def make_office_like(shape, *, seed=0, aa=2):
    """Office-like test radiance: shaded walls and floor, flat and shaded polygons, discs, thin lines, an HDR lamp.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)``.
    seed : int, optional
        Seed of the random layout.
    aa : int, optional
        Supersampling factor per side (box-filtered down, like an anti-aliased render).

    Returns
    -------
    radiance : (H, W, 3) float32 ndarray
        Non-negative and finite. The lamp (radiance about 10, centred at ``(0.12 H, 0.7 W)``)
        makes it HDR; 7 shaded quads, 3 shaded spheres and 5 lines under a pixel wide (dark
        0.02 or bright 1.5) give many strong edges. A given ``(shape, seed, aa)`` always gives
        the same image.
    """
    H, W = shape
    rng = np.random.default_rng(seed)
    r, c = np.mgrid[0 : H * aa, 0 : W * aa].astype(np.float64)
    r = (r + 0.5) / (H * aa)
    c = (c + 0.5) / (W * aa)
    img = np.empty(r.shape + (3,))
    horizon = 0.62
    wall = (0.35 + 0.25 * c + 0.15 * r)[..., None] * np.array([0.9, 0.85, 0.75])
    floor = (0.15 + 0.3 * (r - horizon) + 0.05 * np.sin(9 * c))[..., None] * np.array([0.6, 0.45, 0.3])
    img[...] = np.where((r < horizon)[..., None], wall, floor)
    for _ in range(7):  # shaded convex quads (furniture faces)
        cr, cc = rng.uniform(0.15, 0.85, 2)
        ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
        rad = rng.uniform(0.06, 0.18, 4)
        pr, pc = cr + rad * np.sin(ang), cc + rad * np.cos(ang) * H / W
        neg = np.ones(r.shape, bool)
        pos = np.ones(r.shape, bool)
        for k in range(4):
            a, b = k, (k + 1) % 4
            cross = (pc[b] - pc[a]) * (r - pr[a]) - (pr[b] - pr[a]) * (c - pc[a])
            neg &= cross <= 0
            pos &= cross >= 0
        inside = neg | pos
        base = rng.uniform(0.05, 1.0, 3)
        gr, gc = rng.normal(0, 1.5, 2)
        shade = np.clip(1 + gr * (r - cr) + gc * (c - cc), 0.2, 2)
        img[inside] = (shade[..., None] * base)[inside]
    for _ in range(3):  # shaded spheres
        cr, cc = rng.uniform(0.2, 0.8, 2)
        rad = rng.uniform(0.04, 0.1)
        d2 = ((r - cr) ** 2 + ((c - cc) * W / H) ** 2) / rad**2
        inside = d2 < 1
        nz = np.sqrt(np.clip(1 - d2, 0, 1))
        base = rng.uniform(0.1, 1.0, 3)
        img[inside] = ((0.15 + 0.85 * nz)[..., None] * base)[inside]
    # Thin dark and bright lines (frames, cables): under a pixel wide.
    for _ in range(5):
        a0, a1 = rng.uniform(0, 1, 2)
        ang = rng.uniform(0, np.pi)
        dist = np.abs((r - a0) * np.cos(ang) - (c - a1) * np.sin(ang) * W / H)
        on = dist < 0.6 / H
        img[on] = rng.choice([0.02, 1.5]) * np.ones(3)
    lamp = ((r - 0.12) ** 2 + ((c - 0.7) * W / H) ** 2) < 0.03**2
    img[lamp] = [12.0, 11.0, 9.0]
    img = img.reshape(H, aa, W, aa, 3).mean(axis=(1, 3))
    return img.astype(np.float32)


def make_step_edge(shape, col, lo=0.1, hi=1.0):
    """A vertical step edge: grey ``lo`` left of column ``col``, grey ``hi`` from ``col`` on.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)``.
    col : int
        First column at ``hi``.
    lo, hi : float, optional
        The two levels, in every channel.

    Returns
    -------
    (H, W, 3) float32 ndarray
        ``img[:, :col] == lo`` and ``img[:, col:] == hi``.
    """
    img = np.full(tuple(shape) + (3,), lo, np.float32)
    img[:, col:] = hi
    return img


def make_slanted_step(shape, angle, point, lo=0.1, hi=1.0):
    """A straight step edge through ``point`` along the direction ``angle``, no anti-aliasing.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)``.
    angle : float
        Direction of the edge in radians, counter-clockwise from the column axis as
        displayed (rows grow downwards): ``(dr, dc) = (-sin(angle), cos(angle))``, the
        convention of ``dcm.ldd``.
    point : tuple of float
        ``(row, col)`` the edge passes through.
    lo, hi : float, optional
        The two levels, in every channel.

    Returns
    -------
    (H, W, 3) float32 ndarray
        Grey ``hi`` where ``dr (c - pc) - dc (r - pr) > 0`` (left of the direction as
        displayed), grey ``lo`` elsewhere, pixels exactly on the edge included.
    """
    rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    dr, dc = -np.sin(angle), np.cos(angle)
    pr, pc = point
    side = dr * (cc - pc) - dc * (rr - pr)
    v = np.where(side > 0, hi, lo)
    return np.repeat(v[..., None], 3, axis=2).astype(np.float32)


def make_ramp(shape, offset=(0.2, 0.5, 0.3), d_row=(0.01, 0.0, 0.002), d_col=(0.004, 0.003, 0.0)):
    """A linear ramp: channel ``k`` is ``offset[k] + d_row[k] * r + d_col[k] * c``.

    Parameters
    ----------
    shape : tuple of int
        ``(H, W)``.
    offset, d_row, d_col : sequence of 3 float, optional
        Value at pixel (0, 0) and slope per row and per column of each channel.

    Returns
    -------
    (H, W, 3) float32 ndarray
        The plane, computed in float32. Any linear or bilinear interpolation from
        samples that bracket a pixel reproduces it (up to float32 rounding).
    """
    r, c = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    return np.stack([o + a * r + b * c for o, a, b in zip(offset, d_row, d_col)], axis=-1).astype(np.float32)


def make_box_scene(height=12, width=16):
    """A Mitsuba scene dict: a floor, a red left wall, a sphere and a small area light.

    Edges, a penumbra and a black background at any film size; ids in
    ``scene.shapes()`` order are floor, left, sphere, light. The film has a
    box filter, so pixels are independent. Load it with ``optimize=False``.
    """
    import mitsuba as mi

    T = mi.ScalarTransform4f
    diffuse = lambda rgb: {"type": "diffuse", "reflectance": {"type": "rgb", "value": rgb}}  # noqa: E731
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 3},
        "sensor": {
            "type": "perspective",
            "fov": 40,
            "to_world": T().look_at(origin=[0, 0, 3.5], target=[0, 0, 0], up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "rfilter": {"type": "box"}},
        },
        "floor": {"type": "rectangle", "to_world": T().translate([0, -1, 0]).rotate([1, 0, 0], -90),
                  "bsdf": diffuse([0.7, 0.7, 0.7])},
        "left": {"type": "rectangle", "to_world": T().translate([-1, 0, 0]).rotate([0, 1, 0], 90),
                 "bsdf": diffuse([0.7, 0.1, 0.1])},
        "sphere": {"type": "sphere", "center": [0.2, -0.5, 0], "radius": 0.5, "bsdf": diffuse([0.5, 0.5, 0.5])},
        "light": {"type": "rectangle", "to_world": T().translate([0, 0.99, 0]).rotate([1, 0, 0], 90).scale(0.3),
                  "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [15, 15, 15]}}},
    }


def write_sphere_xml(folder, integrator, name):
    """A 30x30 Mitsuba XML scene, a diffuse sphere under a constant sky, with ``integrator`` (an XML element)."""
    p = folder / name
    p.write_text(
        "<scene version='3.0.0'><sensor type='perspective'><transform name='to_world'><lookat origin='0, 0, -6' "
        "target='0, 0, 0' up='0, 1, 0'/></transform><film type='hdrfilm'><integer name='width' value='30'/>"
        "<integer name='height' value='30'/><rfilter type='box'/></film></sensor>" + integrator +
        "<emitter type='constant'><rgb name='radiance' value='1, 1, 1'/></emitter>"
        "<shape type='sphere'><float name='radius' value='1.5'/><bsdf type='diffuse'>"
        "<rgb name='reflectance' value='0.2, 0.4, 0.6'/></bsdf></shape></scene>")
    return p


@pytest.fixture(scope="session")
def scene_like():
    """:func:`make_scene_like`: a Reference with a background, a rectangle, a disc, ids and lines."""
    return make_scene_like


@pytest.fixture(scope="session")
def office_like():
    """:func:`make_office_like`: office-like HDR radiance with many edges and thin lines."""
    return make_office_like


@pytest.fixture(scope="session")
def step_edge():
    """:func:`make_step_edge`: a vertical step between two grey levels."""
    return make_step_edge


@pytest.fixture(scope="session")
def slanted_step():
    """:func:`make_slanted_step`: a straight step edge at any angle."""
    return make_slanted_step


@pytest.fixture(scope="session")
def ramp():
    """:func:`make_ramp`: a linear ramp per channel."""
    return make_ramp


@pytest.fixture(scope="session")
def box_scene():
    return make_box_scene

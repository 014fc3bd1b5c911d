"""Reference rendering in tiles (Mitsuba crop windows), in-process or on a Dask ``distributed`` cluster.

The film is cut into a grid of crop windows. Each tile renders both halves,
pass by pass, with seeds derived from the reference seed, the half, the pass
and the tile's first row and column, so a render is deterministic for a given
seed and tile layout wherever its tiles run. The ids, depth, normals and
visible lines come from one more task, the same centre-ray cast and
rasterization as :func:`oracle.rendering.render.render_reference`. The
assembled :class:`~oracle.core.Reference` has the same layers and EXR layout
as a local render; its pixels are a statistically equivalent, not
bit-identical, sample (a crop window changes which sample each pixel gets).

Tasks take only the scene's name and the settings, never arrays, so no
shared filesystem is needed for built-in scenes; a Mitsuba ``.xml`` scene
must be readable at the same path on the workers.
"""

from __future__ import annotations

import hashlib
import json
import sys

import numpy as np
from tqdm import tqdm

from ..errors import SceneError
from ..io.cache import cache_paths, cached_reference
from ..io.exr import ExrError, read_reference
from ..stats import derive_seed
from .agreement import scene_lines
from .render import (
    assemble_reference,
    make_sensor,
    primary_hits,
    reference_key,
    resolve_scene,
    scene_integrator,
    spp_passes,
    to_mitsuba,
)
from .scenes import resolve_quality
from .variant import variant

__all__ = ["DEFAULT_TILE", "parse_tile", "tile_windows", "render_tile", "render_hits", "assemble",
           "render_reference_tiled", "get_reference_tiled", "tiled_key"]

#: Work pixels (rows, cols) of one tile: 36 tiles at paper size, 4 at default, 1 at CI quality (fewer,
#: larger tiles spend less on the fixed cost of each Mitsuba render call).
DEFAULT_TILE = (192, 256)


def parse_tile(tile):
    """``(rows, cols)`` of a tile from a pair of ints or a ``"ROWSxCOLS"`` text.

    Raises
    ------
    SceneError
        Anything else, naming the argument.
    """
    if isinstance(tile, str):
        parts = tile.lower().split("x")
        try:
            tile = tuple(int(p) for p in parts)
        except ValueError:
            tile = None
    try:
        rows, cols = (int(v) for v in tile)
    except (TypeError, ValueError):
        raise SceneError(f"tile must be ROWSxCOLS work pixels, e.g. 96x96, got {tile!r}") from None
    if rows < 1 or cols < 1:
        raise SceneError(f"tile must be positive ROWSxCOLS work pixels, got {rows}x{cols}")
    return rows, cols


def tile_windows(work_shape, tile=DEFAULT_TILE):
    """The crop windows covering the film, row by row; edge tiles are smaller.

    Parameters
    ----------
    work_shape : (2,) tuple of int
        Film rows and columns.
    tile : (2,) tuple of int
        Rows and columns of a full tile.

    Returns
    -------
    windows : list of (row, col, rows, cols) tuple of int
    """
    h, w = (int(v) for v in work_shape)
    th, tw = parse_tile(tile)
    return [(r, c, min(th, h - r), min(tw, w - c)) for r in range(0, h, th) for c in range(0, w, tw)]


_SCENES: dict = {}


def _loaded(scene, shape, defines=None, sensor=None):
    """The Mitsuba scene, integrator and description, loaded once per process (tiles of one scene share it)."""
    key = (str(scene), tuple(shape), tuple(sorted((defines or {}).items())), sensor)
    if key not in _SCENES:
        variant()

        desc = resolve_scene(scene, work_shape=shape, defines=defines, sensor=sensor)
        mscene, table = to_mitsuba(desc)
        integ = scene_integrator(desc, mscene)
        _SCENES.clear()  # one scene at a time keeps a worker's memory flat
        _SCENES[key] = (desc, mscene, table, integ)
    return _SCENES[key]


def _settings(quality, spp, work_shape):
    preset = resolve_quality(quality)
    shape = tuple(int(v) for v in (work_shape if work_shape is not None else preset["work_shape"]))
    total = int(preset["spp"] if spp is None else spp)
    if total < 2 or total % 2:
        raise SceneError(f"spp must be an even integer >= 2 (two independent halves), got {spp!r}")
    return preset, shape, total


def render_tile(scene, window, *, quality="default", spp=None, seed=0, work_shape=None, defines=None, sensor=None):
    """Both halves of one crop window of the reference.

    Parameters
    ----------
    scene : str
        Built-in scene name or path to a Mitsuba ``.xml`` file.
    window : (4,) tuple of int
        ``(row, col, rows, cols)`` of the film, from :func:`tile_windows`.
    quality, spp, seed, work_shape, defines, sensor
        As in :func:`oracle.rendering.render.render_reference`.

    Returns
    -------
    halves : (2, rows, cols, 3) float32 ndarray
    """
    _, shape, total = _settings(quality, spp, work_shape)
    desc, mscene, _, integ = _loaded(scene, shape, defines, sensor)
    import mitsuba as mi  # deferred: mitsuba, only rendering needs it

    r0, c0, th, tw = (int(v) for v in window)
    shape = tuple(desc.work_shape)
    sensor = make_sensor(desc, shape, crop=(r0, c0, th, tw))
    sensor_rest = make_sensor(desc, shape, sampler="independent", crop=(r0, c0, th, tw))
    half_spp = total // 2
    halves = np.zeros((2, th, tw, 3), np.float32)
    for half in range(2):
        acc = np.zeros((th, tw, 3), np.float64)
        for k, n in enumerate(spp_passes(half_spp)):
            sens = sensor if n % 4 == 0 else sensor_rest
            img = mi.render(mscene, sensor=sens, integrator=integ, seed=derive_seed(int(seed), half, k, r0, c0),
                            spp=n)
            acc += np.array(img, dtype=np.float64)[..., :3] * n
        halves[half] = (acc / half_spp).astype(np.float32)
    return halves


def render_hits(scene, *, quality="default", work_shape=None, defines=None, sensor=None):
    """Ids, depth, normal and visible lines of the whole film (cheap: one ray per pixel and a raster).

    Returns
    -------
    ids : (H, W) uint32 ndarray
    depth : (H, W) float32 ndarray
    normal : (H, W, 3) float32 ndarray
    lines : (H, W) bool ndarray
    raster : (H, W) uint32 ndarray
        pyrender's ids, for the agreement figures of an XML scene.
    """
    _, shape, _ = _settings(quality, 2, work_shape)
    desc, mscene, table, _ = _loaded(scene, shape, defines, sensor)
    shape = tuple(desc.work_shape)
    ids, depth, normal = primary_hits(mscene, make_sensor(desc, shape), table, shape)
    lines, raster = scene_lines(desc, shape, ids, depth)
    return ids, depth, normal, lines, raster


def assemble(tiles, windows, work_shape):
    """Paste tile halves into the full film.

    Parameters
    ----------
    tiles : sequence of (2, rows, cols, 3) float32 ndarray
        One per window, in the same order.
    windows : sequence of (row, col, rows, cols) tuple of int
        Covering the film exactly once.
    work_shape : (2,) tuple of int

    Returns
    -------
    halves : (2, H, W, 3) float32 ndarray
    """
    h, w = (int(v) for v in work_shape)
    halves = np.zeros((2, h, w, 3), np.float32)
    covered = np.zeros((h, w), np.int32)
    for img, (r0, c0, th, tw) in zip(tiles, windows, strict=True):
        img = np.asarray(img, np.float32)
        if img.shape != (2, th, tw, 3):
            raise ValueError(f"tile at row {r0}, col {c0}: expected shape {(2, th, tw, 3)}, got {img.shape}")
        halves[:, r0:r0 + th, c0:c0 + tw] = img
        covered[r0:r0 + th, c0:c0 + tw] += 1
    if not (covered == 1).all():
        raise ValueError("windows must cover every pixel of the film exactly once")
    return halves


def render_reference_tiled(scene, *, quality="default", spp=None, seed=0, work_shape=None, tile=DEFAULT_TILE,
                           client=None, progress=True, defines=None, sensor=None):
    """Render a reference tile by tile, on a Dask cluster or in this process.

    Parameters
    ----------
    scene : str or Path
        Built-in scene name or path to a Mitsuba 3 ``.xml`` file.
    quality, spp, seed, work_shape, defines, sensor
        As in :func:`oracle.rendering.render.render_reference` (``defines``
        and ``sensor`` for XML scenes only).
    tile : (2,) tuple of int or str, optional
        Rows and columns of a tile (``"192x256"``).
    client : distributed.Client, optional
        Renders the tiles on its workers, each as soon as one is free; in
        this process, one after the other, without.
    progress : bool
        A progress bar of tiles on stderr (with the number of workers).

    Returns
    -------
    Reference
        Layers and metadata as from ``render_reference``, plus
        ``meta["tiles"]`` (``"ROWSxCOLS"``).
    """
    preset, shape, total = _settings(quality, spp, work_shape)
    seed = int(seed)
    if seed < 0:
        raise SceneError(f"seed must be >= 0, got {seed}")
    tile = parse_tile(tile)
    scene = str(scene)
    # A bad name or file fails here, before any task; an XML scene keeps its film's aspect as locally.
    desc = resolve_scene(scene, work_shape=work_shape, quality=quality, defines=defines, sensor=sensor)
    shape = tuple(desc.work_shape)
    windows = tile_windows(shape, tile)
    xml = dict(defines=dict(defines) if defines else None, sensor=sensor)
    kw = dict(quality=quality, spp=total, seed=seed, work_shape=shape, **xml)
    tiles = [None] * len(windows)
    bar = tqdm(total=len(windows), unit="tile", desc=f"render {desc.name} {shape[1]}x{shape[0]} in tiles",
               file=sys.stderr, disable=not progress, leave=True, dynamic_ncols=True)
    with bar:
        if client is None:
            hits = render_hits(scene, quality=quality, work_shape=shape, **xml)
            for k, window in enumerate(windows):
                tiles[k] = render_tile(scene, window, **kw)
                bar.update(1)
        else:
            from distributed import as_completed  # deferred: distributed, only cluster runs need it

            # the key names the task on the dashboard; the options' digest keeps two variants of a scene apart
            opts = hashlib.sha256(json.dumps(xml, sort_keys=True).encode()).hexdigest()[:8]
            token = f"{desc.name}-{seed}-{total}-{shape[0]}x{shape[1]}-{tile[0]}x{tile[1]}-{opts}"
            hits_fut = client.submit(render_hits, scene, quality=quality, work_shape=shape, **xml, pure=False,
                                     key=f"reference-hits-{token}")
            futs = {client.submit(render_tile, scene, window, **kw, pure=False,
                                  key=f"reference-tile-{token}-{window[0]}-{window[1]}"): k
                    for k, window in enumerate(windows)}
            try:
                for fut in as_completed(list(futs), loop=client.loop):
                    tiles[futs[fut]] = fut.result()
                    bar.set_postfix_str(_workers(client))
                    bar.update(1)
                hits = hits_fut.result()
            except BaseException:
                client.cancel([hits_fut, *futs])
                raise
    ids, depth, normal, lines, raster = hits
    return assemble_reference(desc, assemble(tiles, windows, shape), ids=ids, depth=depth, normal=normal,
                              lines=lines, raster=raster, spp=total, seed=seed, scale=int(preset["scale"]),
                              quality=quality if work_shape is None and spp is None else f"{quality} (custom)",
                              extra={"tiles": f"{tile[0]}x{tile[1]}"})


def _workers(client):
    try:
        n = int(client.scheduler_info(n_workers=0).get("n_workers", 0))
    except Exception:  # the count is display only
        return ""
    return f"{n} worker{'s' if n != 1 else ''}"


def tiled_key(scene, *, quality="default", spp=None, seed=0, work_shape=None, tile=DEFAULT_TILE, defines=None,
              sensor=None):
    """The cache key of a tiled reference: the local key plus the tile layout (it changes the pixels)."""
    return _with_tiles(reference_key(scene, quality=quality, spp=spp, seed=seed, work_shape=work_shape,
                                     defines=defines, sensor=sensor), tile)


def _with_tiles(key, tile):
    return {**key, "tiles": list(parse_tile(tile))}


def get_reference_tiled(scene, *, quality="default", spp=None, seed=0, work_shape=None, tile=DEFAULT_TILE,
                        client=None, cache_dir=None, progress=True, defines=None, sensor=None):
    """A reference from the cache, rendering it in tiles only if absent.

    A reference rendered locally with the same settings is used when it is
    cached, so that a cluster run scores against the very reference a local
    run uses; otherwise the tiled reference is cached under
    :func:`tiled_key`.

    Returns
    -------
    reference : Reference
    path : Path
        The cached EXR file.
    """
    xml = dict(defines=defines, sensor=sensor)
    # one key (resolving an XML scene parses it): the local render's, and the tiled one is it plus the tiles
    local_key = reference_key(scene, quality=quality, spp=spp, seed=seed, work_shape=work_shape, **xml)
    local, _ = cache_paths(local_key, cache_dir=cache_dir)
    if local.is_file():
        try:
            return read_reference(local, allow_nonfinite=True), local
        except ExrError:
            pass  # unreadable: render it in tiles instead
    key = _with_tiles(local_key, tile)

    def produce():
        return render_reference_tiled(scene, quality=quality, spp=spp, seed=seed, work_shape=work_shape, tile=tile,
                                      client=client, progress=progress, **xml)

    return cached_reference(key, produce, cache_dir=cache_dir)

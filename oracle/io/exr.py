"""Reference images as multi-layer OpenEXR files: write them, read any user EXR safely, describe one.

File format (the documented names a user follows to bring an own EXR)
----------------------------------------------------------------------
One single-part scanline file, ZIP compressed, channels

==================================  ========  ==============================================
channel                             type      meaning
==================================  ========  ==============================================
``R``, ``G``, ``B``                 FLOAT     linear radiance of the work image (required)
``id``                              UINT      object id of the primary hit at the pixel centre
``line``                            HALF      visible-line buffer, 0.0 or 1.0 (read as > 0.5)
``Z``                               FLOAT     depth
``N.X``, ``N.Y``, ``N.Z``           FLOAT     shading normal
``half0.R`` ... ``half1.B``         FLOAT     the two independent half renders
==================================  ========  ==============================================

``line`` is HALF because 0 and 1 are exact in half and viewers show it as a
picture. On reading, any pixel type is accepted for every channel; HALF is
converted to float32 and an ``id`` stored as FLOAT or HALF is accepted only if
every value is a non-negative integer.

Header: ``dcm.format`` (:data:`FORMAT`), ``dcm.meta`` (the whole ``ref.meta``
as JSON, so it round-trips with types) and one readable string attribute
``dcm.<key>`` per metadata item.

Safety
------
Before the OpenEXR library sees a file, :func:`read_header` parses the header
in pure Python and checks what it claims: magic number, version, attribute
sizes, channel list, data window, at most :data:`MAX_VALUES` pixel values, and
that every chunk in the offset table lies inside the file (which is how a
truncated file is caught). Only then does the library decode pixels, and any
exception it raises becomes an :class:`ExrError` naming the file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import OpenEXR

from ..core import Reference
from .exr_header import MAX_VALUES, ChannelSpec, ExrError, PartHeader, read_header
from .files import atomic_path, json_default
from .yca import yca_to_rgb

__all__ = [
    "ExrError",
    "FORMAT",
    "MAX_VALUES",
    "ChannelSpec",
    "PartHeader",
    "read_header",
    "write_reference",
    "read_reference",
    "read_and_inspect",
    "inspect_exr",
]

FORMAT = "dcm-bench-reference 1"
META_PREFIX = "dcm."

# What _choose_rgb returns for a luminance/chroma file: its channels, not R, G, B.
_YCA = {"Y": "Y", "RY": "RY", "BY": "BY"}

_LAYER_NAMES = {
    "ids": ("id",),
    "lines": ("line",),
    "depth": ("Z",),
    "normal": ("N.X", "N.Y", "N.Z"),
    "halves": tuple(f"half{k}.{c}" for k in (0, 1) for c in "RGB"),
}


# ---------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------
def write_reference(path, ref):
    """Write a reference as one multi-layer OpenEXR file, atomically.

    Parameters
    ----------
    path : str or Path
        Destination; its directory must exist. The file is written to a
        temporary name in that directory and moved into place with
        ``os.replace``, so readers never see a partial file.
    ref : Reference
        Its optional layers are written when present; ``ref.meta`` goes into
        the header (it must be JSON-serialisable; tuples come back as lists).

    Returns
    -------
    path : Path
    """
    if not isinstance(ref, Reference):
        raise TypeError(f"ref must be a Reference, got {type(ref).__name__}")
    path = Path(path)
    if not path.parent.is_dir():
        raise ExrError(f"{path}: directory {path.parent} does not exist")
    try:
        meta_json = json.dumps(ref.meta, sort_keys=True, default=json_default)
    except TypeError as exc:
        raise ValueError(f"ref.meta: {exc}") from None

    rad = ref.radiance
    channels = {c: np.ascontiguousarray(rad[:, :, k]) for k, c in enumerate("RGB")}
    if ref.ids is not None:
        channels["id"] = np.ascontiguousarray(ref.ids, dtype=np.uint32)
    if ref.lines is not None:
        channels["line"] = ref.lines.astype(np.float16)
    if ref.depth is not None:
        channels["Z"] = np.ascontiguousarray(ref.depth, dtype=np.float32)
    if ref.normal is not None:
        for k, c in enumerate(_LAYER_NAMES["normal"]):
            channels[c] = np.ascontiguousarray(ref.normal[:, :, k])
    if ref.halves is not None:
        for k, c in enumerate(_LAYER_NAMES["halves"]):
            channels[c] = np.ascontiguousarray(ref.halves[k // 3, :, :, k % 3])

    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        META_PREFIX + "format": FORMAT,
        META_PREFIX + "meta": meta_json,
    }
    for key, value in ref.meta.items():
        name = META_PREFIX + str(key)
        # Readable copies for exrheader users; names over 31 bytes would need long-name files.
        if len(name.encode()) <= 31 and name not in header:
            header[name] = value if isinstance(value, str) else json.dumps(value, default=json_default)

    return write_exr_atomic(path, header, channels)


def write_exr_atomic(path, header, channels):
    """Write an OpenEXR file through a temporary beside it, so readers never see a partial file.

    Parameters
    ----------
    path : str or Path
    header : dict
        OpenEXR header attributes.
    channels : dict of str to (H, W) ndarray

    Returns
    -------
    path : Path
    """
    path = Path(path)
    # OpenEXR.File turns the dict's values into Channel objects: hand it a copy.
    with atomic_path(path) as tmp, OpenEXR.File(header, dict(channels)) as f:
        f.write(tmp)
    return path


# ---------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------
def _choose_rgb(part, path):
    """The channel names to read as R, G, B (``{'R': 'R', ...}``, or ``'Y'`` thrice for grey); else raise."""
    names = set(part.channel_names)
    if {"R", "G", "B"} <= names:
        return {c: c for c in "RGB"}
    if "Y" in names:
        if {"RY", "BY"} <= names:
            return dict(_YCA)  # luminance/chroma: converted to RGB by oracle.io.yca
        if names & {"RY", "BY"}:
            raise ExrError(f"{path}: luminance/chroma image with only one of RY, BY; RGB needs both")
        return {c: "Y" for c in "RGB"}  # a luminance-only image is read as grey
    layers = sorted({n.rsplit(".", 1)[0] for n in names if "." in n
                     and all(f"{n.rsplit('.', 1)[0]}.{c}" in names for c in "RGB")})
    layers = [lay for lay in layers if not lay.startswith(("half0", "half1"))]
    if part.views and part.views[0] in layers:
        layers = [part.views[0]]  # the default view of a multi-view file
    if len(layers) == 1:
        return {c: f"{layers[0]}.{c}" for c in "RGB"}
    shown = ", ".join(sorted(names)[:12]) + (", ..." if len(names) > 12 else "")
    if layers:
        raise ExrError(f"{path}: no plain R, G, B channels and several RGB layers ({', '.join(layers)}); "
                       "rename the one to use to R, G, B")
    raise ExrError(f"{path}: no RGB channels (has {shown}); a reference needs R, G, B")


def _select_part(parts, path):
    errors = []
    for part in parts:
        try:
            return part, _choose_rgb(part, path)
        except ExrError as exc:
            errors.append(exc)
    raise errors[0]


@contextlib.contextmanager
def _captured_output(sink):
    """Collect what the library prints (its C++ code warns on stdout) into ``sink`` instead of the terminal."""
    text = io.StringIO()
    saved = {}
    with tempfile.TemporaryFile() as tmp:
        for stream, fd in ((sys.stdout, 1), (sys.stderr, 2)):
            try:
                stream.flush()
                saved[fd] = os.dup(fd)
                os.dup2(tmp.fileno(), fd)
            except (OSError, ValueError, AttributeError):
                pass
        try:
            with contextlib.redirect_stdout(text), contextlib.redirect_stderr(text):
                yield
        finally:
            for fd, dup in saved.items():
                os.dup2(dup, fd)
                os.close(dup)
            tmp.seek(0)
            sink.append(tmp.read(4096).decode("utf-8", "replace") + text.getvalue()[:4096])


def _decode(path, part_index):
    """Decode every channel of one part with the OpenEXR library; wrap its exceptions and warnings."""
    printed = []
    try:
        with _captured_output(printed), OpenEXR.File(str(path), separate_channels=True) as f:
            parts = f.parts
            arrays = None
            if part_index < len(parts):
                arrays = {name: ch.pixels for name, ch in parts[part_index].channels.items()}
    except (RuntimeError, ValueError, OSError, UnicodeError, MemoryError, TypeError) as exc:
        detail = str(exc).replace(str(path), "").replace("''", "").strip(" :")
        raise ExrError(f"{path}: cannot decode the pixel data ({type(exc).__name__}: {detail[:200]})") from None
    if arrays is None:
        said = " ".join(" ".join(printed).replace(str(path), "").split())
        raise ExrError(f"{path}: damaged file: the OpenEXR library could not decode part {part_index}"
                       + (f" ({said[:200]})" if said else ""))
    return arrays


@dataclasses.dataclass
class _Loaded:
    path: Path
    parts: list
    part: PartHeader
    rgb_names: dict
    arrays: dict
    _rad: np.ndarray | None = None


def _load(path):
    path = Path(path)
    parts = read_header(path)
    part, rgb_names = _select_part(parts, path)
    wanted = set(rgb_names.values())
    for names in _LAYER_NAMES.values():
        wanted.update(names)
    yca = rgb_names == _YCA
    for ch in part.channels:
        if yca and ch.name in ("RY", "BY") and (ch.x_sampling, ch.y_sampling) == (2, 2):
            continue  # OpenEXR's luminance/chroma layout: chroma at every second pixel and row
        if ch.name in wanted and (ch.x_sampling, ch.y_sampling) != (1, 1):
            raise ExrError(
                f"{path}: channel sizes disagree: {ch.name!r} is subsampled {ch.x_sampling}x{ch.y_sampling} "
                f"({-(-part.width // ch.x_sampling)}x{-(-part.height // ch.y_sampling)}) but the image is "
                f"{part.width}x{part.height}"
            )
    arrays = _decode(path, part.index)
    shape = (part.height, part.width)
    x0, y0 = part.data_window[0], part.data_window[1]
    chroma_shape = (len(range(y0 % 2, part.height, 2)), len(range(x0 % 2, part.width, 2)))
    for name in sorted(wanted & set(arrays)):
        expected = chroma_shape if yca and name in ("RY", "BY") and arrays[name].shape != shape else shape
        if arrays[name].shape != expected:
            raise ExrError(
                f"{path}: channel sizes disagree: {name!r} is {arrays[name].shape} but the image is {shape}"
                + (f" (chroma subsampled 2x2: {chroma_shape})" if expected != shape else "")
            )
    missing = [n for n in set(rgb_names.values()) if n not in arrays]
    if missing:
        raise ExrError(f"{path}: damaged file: channel(s) {', '.join(sorted(missing))} could not be decoded")
    return _Loaded(path, parts, part, rgb_names, arrays)


def _ids_from(arr, path):
    if arr.dtype == np.uint32:
        return arr
    vals = arr.astype(np.float64)
    ok = np.isfinite(vals) & (vals >= 0) & (vals <= 2**32 - 1) & (vals == np.round(vals))
    if not ok.all():
        raise ExrError(f"{path}: channel 'id' has {int((~ok).sum())} values that are not non-negative integers")
    return vals.astype(np.uint32)


def _nonfinite_message(rad, path):
    n_nan = int(np.isnan(rad).sum())
    n_inf = int(np.isinf(rad).sum())
    n_px = int((~np.isfinite(rad)).any(axis=2).sum())
    return (f"{path}: radiance has non-finite values ({n_nan} NaN, {n_inf} Inf, in {n_px} of "
            f"{rad.shape[0] * rad.shape[1]} pixels); samplers cannot use it")


def _radiance(loaded):
    """The file's RGB radiance, converted once per load (a luminance/chroma image needs a filter pass)."""
    if loaded._rad is None:
        loaded._rad = _convert_radiance(loaded)
    return loaded._rad


def _convert_radiance(loaded):
    a = loaded.arrays
    if loaded.rgb_names == _YCA:
        chroma = loaded.part.attributes.get("chromaticities")
        x0, y0 = loaded.part.data_window[0], loaded.part.data_window[1]
        try:
            return yca_to_rgb(a["Y"], a["RY"], a["BY"], chromaticities=chroma, origin=(y0, x0))
        except ValueError as exc:
            raise ExrError(f"{loaded.path}: luminance/chroma image: {exc}") from None
    return np.stack([a[loaded.rgb_names[c]] for c in "RGB"], axis=-1).astype(np.float32, copy=False)


def _reference_from(loaded, allow_nonfinite):
    a, path = loaded.arrays, loaded.path
    rad = _radiance(loaded)
    if not allow_nonfinite and not np.isfinite(rad).all():
        raise ExrError(_nonfinite_message(rad, path))

    def layer(key):
        names = _LAYER_NAMES[key]
        present = [n for n in names if n in a]
        if not present:
            return None
        if len(present) != len(names):
            missing = [n for n in names if n not in a]
            raise ExrError(f"{path}: incomplete layer: has {', '.join(present)} but not {', '.join(missing)}")
        return [a[n] for n in names]

    ids = layer("ids")
    lines = layer("lines")
    depth = layer("depth")
    normal = layer("normal")
    halves = layer("halves")
    meta = {}
    raw_meta = loaded.part.attributes.get(META_PREFIX + "meta")
    if isinstance(raw_meta, str):
        try:
            meta = json.loads(raw_meta)
        except json.JSONDecodeError:
            raise ExrError(f"{path}: header attribute dcm.meta is not valid JSON") from None
        if not isinstance(meta, dict):
            raise ExrError(f"{path}: header attribute dcm.meta is not a JSON object")
    return Reference(
        radiance=rad,
        ids=None if ids is None else _ids_from(ids[0], path),
        lines=None if lines is None else lines[0].astype(np.float32) > 0.5,
        depth=None if depth is None else depth[0].astype(np.float32),
        normal=None if normal is None else np.stack(normal, axis=-1).astype(np.float32),
        halves=None if halves is None else np.stack(halves, axis=-1).reshape(
            halves[0].shape + (2, 3)).transpose(2, 0, 1, 3).astype(np.float32),
        meta=meta,
    )


def read_reference(path, *, allow_nonfinite=False):
    """Read a reference (ours or any user EXR with R, G, B).

    Parameters
    ----------
    path : str or Path
    allow_nonfinite : bool, optional
        Return radiance with NaN/Inf instead of refusing it (for inspection
        only: :class:`~oracle.core.PixelOracle` still refuses such a reference).

    Returns
    -------
    Reference
        ``radiance`` is float32 (half input is converted); layers absent from
        the file are None; ``meta`` is the written metadata, or ``{}``.

    Raises
    ------
    ExrError
        With the file and the problem: not found, not an EXR file, truncated,
        damaged, no RGB channels, channel sizes that
        disagree, or NaN/Inf radiance (with counts).

    Notes
    -----
    RGB is taken from ``R``, ``G``, ``B``; else from luminance/chroma ``Y``,
    ``RY``, ``BY`` (converted as OpenEXR does, :mod:`oracle.io.yca`); else
    from a luminance-only ``Y`` (grey); else from the default view of a multi-view file or the only
    ``layer.R/G/B`` triple. Other layers use the names in the module
    docstring. For a multi-part file the first part with RGB is used.
    """
    return _reference_from(_load(path), allow_nonfinite)


def _channel_stats(arr):
    vals = arr.astype(np.float64) if arr.dtype != np.uint32 else arr
    finite = np.isfinite(vals) if arr.dtype != np.uint32 else np.ones(arr.shape, bool)
    fv = vals[finite]
    return {
        "min": float(fv.min()) if fv.size else None,
        "max": float(fv.max()) if fv.size else None,
        "nan": int(np.isnan(vals).sum()) if arr.dtype != np.uint32 else 0,
        "inf": int(np.isinf(vals).sum()) if arr.dtype != np.uint32 else 0,
    }


def _describe(loaded):
    part = loaded.part
    info = {
        "path": str(loaded.path),
        "file_size": loaded.path.stat().st_size,
        "n_parts": len(loaded.parts),
        "part": part.index,
        "part_name": part.name,
        "storage": part.storage,
        "compression": part.compression,
        "size": (part.height, part.width),
        "data_window": part.data_window,
        "display_window": part.display_window,
        "views": list(part.views),
        "rgb_from": dict(loaded.rgb_names),
        "channels": [],
        "metadata": {},
        "attributes": {},
    }
    for ch in part.channels:
        entry = {"name": ch.name, "type": ch.pixel_type, "sampling": (ch.x_sampling, ch.y_sampling)}
        if ch.name in loaded.arrays:
            entry.update(_channel_stats(loaded.arrays[ch.name]))
        info["channels"].append(entry)
    rad = _radiance(loaded)
    bad = ~np.isfinite(rad)
    info["radiance_nonfinite"] = {
        "nan": int(np.isnan(rad).sum()),
        "inf": int(np.isinf(rad).sum()),
        "pixels": int(bad.any(axis=2).sum()),
    }
    for key, value in part.attributes.items():
        if key.startswith(META_PREFIX) and key != META_PREFIX + "meta":
            info["metadata"][key[len(META_PREFIX):]] = value
        elif key not in ("dataWindow", "displayWindow", "compression", "type", META_PREFIX + "meta"):
            info["attributes"][key] = value
    raw_meta = part.attributes.get(META_PREFIX + "meta")
    if isinstance(raw_meta, str):
        # The typed JSON copy wins over the readable string copies.
        try:
            info["metadata"].update(json.loads(raw_meta))
        except (json.JSONDecodeError, TypeError, ValueError):
            info["metadata"]["meta"] = raw_meta
    return info


def inspect_exr(path):
    """Describe an EXR file: channels, size, per-channel value range, non-finite counts, metadata.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    info : dict
        ``size`` ``(rows, cols)``; ``channels`` a list of dicts with ``name``,
        ``type``, ``sampling``, ``min``, ``max`` (over finite values), ``nan``,
        ``inf``; ``radiance_nonfinite`` counts; ``metadata`` the ``dcm.*``
        attributes; ``attributes`` the other header attributes; plus
        ``storage``, ``compression``, ``data_window``, ``views``, ``rgb_from``.

    Raises
    ------
    ExrError
        As :func:`read_reference`, except that NaN/Inf radiance is reported
        in the result instead of refused.
    """
    return _describe(_load(path))


def read_and_inspect(path, *, allow_nonfinite=True):
    """:func:`read_reference` and :func:`inspect_exr` from one decode of the file."""
    loaded = _load(path)
    return _reference_from(loaded, allow_nonfinite), _describe(loaded)

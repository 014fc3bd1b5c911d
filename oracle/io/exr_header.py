"""The EXR header validator: parse and check what a file claims before any pixel is decoded.

:func:`read_header` reads the header in pure Python and checks the magic
number, version, attribute sizes, channel list, data window, at most
:data:`MAX_VALUES` pixel values, and that every chunk in the offset table lies
inside the file (which is how a truncated file is caught).
"""

from __future__ import annotations

import dataclasses
import math
import mmap
import os
import struct
from pathlib import Path

import numpy as np

from ..errors import ReferenceFileError

__all__ = ["ExrError", "MAX_VALUES", "ChannelSpec", "PartHeader", "read_header"]

# 2**28 values is 1 GiB of float32: far above a paper-size reference with
# every layer (1536 x 1026 x 16 = 2.5e7), far below what a fuzzed header asks.
MAX_VALUES = 2**28
MAGIC = 20000630

_PIXEL_TYPES = {0: "uint", 1: "half", 2: "float"}
_COMPRESSION_NAMES = (
    "none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab",
    "htj2k256", "htj2k32", "lj2k", "zstd",
)
# Scanlines per chunk for each compression (OpenEXR's ImfCompression.cpp);
# None where unknown to us, in which case the chunk count is not cross-checked.
_LINES_PER_CHUNK = (1, 1, 1, 16, 32, 16, 32, 32, 32, 256, 256, 32, None, None)
_REQUIRED = ("channels", "compression", "dataWindow", "displayWindow", "lineOrder",
             "pixelAspectRatio", "screenWindowCenter", "screenWindowWidth")
_FLAG_TILED, _FLAG_LONG_NAMES, _FLAG_DEEP, _FLAG_MULTIPART = 0x200, 0x400, 0x800, 0x1000

class ExrError(ReferenceFileError):
    """An EXR file that cannot be read as a reference; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    """One entry of an EXR channel list."""

    name: str
    pixel_type: str  # "uint", "half" or "float"
    x_sampling: int = 1
    y_sampling: int = 1


@dataclasses.dataclass(frozen=True)
class PartHeader:
    """What one part's header claims, checked for consistency.

    ``data_window`` is ``(xmin, ymin, xmax, ymax)`` inclusive, as in the file.
    ``attributes`` maps every attribute name to a printable value.
    """

    index: int
    name: str | None
    storage: str  # "scanlineimage" or "tiledimage"
    compression: str
    channels: tuple
    data_window: tuple
    display_window: tuple
    views: tuple
    attributes: dict

    @property
    def width(self):
        return self.data_window[2] - self.data_window[0] + 1

    @property
    def height(self):
        return self.data_window[3] - self.data_window[1] + 1

    @property
    def channel_names(self):
        return [c.name for c in self.channels]


# ---------------------------------------------------------------------------------------------
# Header pre-check: pure Python over a read-only memory map, so nothing is allocated from what
# the header claims.
# ---------------------------------------------------------------------------------------------
class _Cursor:
    def __init__(self, buf, pos, end, path, where="the file"):
        self.buf, self.pos, self.end, self.path, self.where = buf, pos, end, path, where

    def fail(self, what):
        raise ExrError(f"{self.path}: {what}")

    def need(self, n, what):
        if n < 0 or self.pos + n > self.end:
            self.fail(f"truncated header: {what} runs past the end of {self.where} ({self.end} bytes)")

    def unpack(self, fmt, what):
        n = struct.calcsize(fmt)
        self.need(n, what)
        vals = struct.unpack_from(fmt, self.buf, self.pos)
        self.pos += n
        return vals

    def cstring(self, limit, what):
        end = self.buf.find(b"\0", self.pos, min(self.end, self.pos + limit + 1))
        if end < 0:
            if self.pos + limit + 1 > self.end:
                self.fail(f"truncated header: {what} runs past the end of {self.where} ({self.end} bytes)")
            self.fail(f"damaged header: {what} longer than {limit} bytes")
        raw = bytes(self.buf[self.pos:end])
        self.pos = end + 1
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            self.fail(f"damaged header: {what} is not valid text ({raw[:20]!r})")


def _decode_channels(data, path):
    cur = _Cursor(data, 0, len(data), path, where="the channel list")
    out = []
    while True:
        name = cur.cstring(255, "channel name")
        if name == "":
            break
        ptype, _linear, xs, ys = cur.unpack("<iB3xii", f"channel {name!r}")
        if ptype not in _PIXEL_TYPES:
            cur.fail(f"damaged header: channel {name!r} has unknown pixel type {ptype}")
        if xs < 1 or ys < 1:
            cur.fail(f"damaged header: channel {name!r} has sampling {xs}x{ys} (must be >= 1)")
        out.append(ChannelSpec(name, _PIXEL_TYPES[ptype], xs, ys))
    if not out:
        raise ExrError(f"{path}: the channel list is empty")
    if len({c.name for c in out}) != len(out):
        raise ExrError(f"{path}: damaged header: duplicate channel names")
    return tuple(out)


def _decode_value(type_name, data):
    """A printable value for the attribute types a user is likely to care about."""
    try:
        if type_name == "string":
            return data.decode("utf-8", "replace")
        if type_name == "int":
            return struct.unpack("<i", data)[0]
        if type_name == "float":
            return struct.unpack("<f", data)[0]
        if type_name == "double":
            return struct.unpack("<d", data)[0]
        if type_name in ("v2i", "box2i"):
            return struct.unpack(f"<{len(data) // 4}i", data)
        if type_name in ("v2f", "v3f", "box2f", "chromaticities", "m33f", "m44f"):
            return tuple(round(v, 7) for v in struct.unpack(f"<{len(data) // 4}f", data))
        if type_name == "stringvector":
            items, pos = [], 0
            while pos + 4 <= len(data):
                (n,) = struct.unpack_from("<i", data, pos)
                if n < 0 or pos + 4 + n > len(data):
                    break
                items.append(data[pos + 4:pos + 4 + n].decode("utf-8", "replace"))
                pos += 4 + n
            return tuple(items)
        if type_name == "compression":
            return _COMPRESSION_NAMES[data[0]] if data[0] < len(_COMPRESSION_NAMES) else int(data[0])
        if type_name == "lineOrder":
            return {0: "increasing_y", 1: "decreasing_y", 2: "random_y"}.get(data[0], int(data[0]))
        if type_name == "tiledesc":
            w, h, mode = struct.unpack("<IIB", data)
            return {"x_size": w, "y_size": h, "level_mode": mode & 0x0F, "rounding": mode >> 4}
        if type_name == "preview":
            return "preview {}x{}".format(*struct.unpack_from("<II", data))
    except (struct.error, IndexError):
        return f"<damaged {type_name}, {len(data)} bytes>"
    return f"<{type_name}, {len(data)} bytes>"


def _level_sizes(n, levels, rounding):
    sizes = []
    for lev in range(levels):
        s = n >> lev if rounding == 0 else -((-n) // (1 << lev))
        sizes.append(max(s, 1))
    return sizes


def _n_levels(n, rounding):
    if n <= 1:
        return 1
    return (math.floor if rounding == 0 else math.ceil)(math.log2(n)) + 1


def _tiled_chunk_count(width, height, tiles, path):
    tw, th, level_mode, rounding = tiles["x_size"], tiles["y_size"], tiles["level_mode"], tiles["rounding"]
    if tw < 1 or th < 1:
        raise ExrError(f"{path}: damaged header: tile size {tw}x{th}")
    if level_mode not in (0, 1, 2) or rounding not in (0, 1):
        raise ExrError(f"{path}: damaged header: unknown tile level mode {level_mode}/{rounding}")
    if level_mode == 0:
        xs, ys = [width], [height]
        pairs = [(0, 0)]
    elif level_mode == 1:
        n = _n_levels(max(width, height), rounding)
        xs, ys = _level_sizes(width, n, rounding), _level_sizes(height, n, rounding)
        pairs = [(k, k) for k in range(n)]
    else:
        xs = _level_sizes(width, _n_levels(width, rounding), rounding)
        ys = _level_sizes(height, _n_levels(height, rounding), rounding)
        pairs = [(i, j) for j in range(len(ys)) for i in range(len(xs))]
    counts = [-(-xs[i] // tw) * -(-ys[j] // th) for i, j in pairs]
    return sum(counts), counts[0]


def _parse_part(cur, index, flags, multipart):
    path = cur.path
    # Names are at most 31 bytes without the long-names flag; accept 255 either way.
    name_limit = 255
    raw = {}
    while True:
        aname = cur.cstring(name_limit, "attribute name")
        if aname == "":
            break
        atype = cur.cstring(name_limit, f"type of attribute {aname!r}")
        (size,) = cur.unpack("<i", f"size of attribute {aname!r}")
        if size < 0:
            cur.fail(f"damaged header: attribute {aname!r} has negative size {size}")
        cur.need(size, f"attribute {aname!r} ({size} bytes)")
        raw[aname] = (atype, bytes(cur.buf[cur.pos:cur.pos + size]))
        cur.pos += size
    if not raw and multipart:
        return None  # the empty header that ends a multi-part header list
    missing = [a for a in _REQUIRED if a not in raw]
    if missing:
        cur.fail(f"damaged header: missing required attribute(s) {', '.join(missing)}")

    def typed(aname, expected, size=None):
        atype, data = raw[aname]
        if atype != expected or (size is not None and len(data) != size):
            cur.fail(f"damaged header: attribute {aname!r} is {atype!r} of {len(data)} bytes, expected {expected!r}")
        return data

    channels = _decode_channels(typed("channels", "chlist"), path)
    comp = typed("compression", "compression", 1)[0]
    if comp >= len(_COMPRESSION_NAMES):
        cur.fail(f"damaged header: unknown compression {comp}")
    dw = struct.unpack("<4i", typed("dataWindow", "box2i", 16))
    dsp = struct.unpack("<4i", typed("displayWindow", "box2i", 16))
    if dw[2] < dw[0] or dw[3] < dw[1]:
        cur.fail(f"damaged header: empty or inverted data window {dw}")
    if dsp[2] < dsp[0] or dsp[3] < dsp[1]:
        cur.fail(f"damaged header: empty or inverted display window {dsp}")
    width, height = dw[2] - dw[0] + 1, dw[3] - dw[1] + 1
    n_values = sum(-(-width // c.x_sampling) * -(-height // c.y_sampling) for c in channels)
    if n_values > MAX_VALUES:
        cur.fail(
            f"header claims {width}x{height} pixels with {len(channels)} channels "
            f"({n_values} values), more than the limit of {MAX_VALUES}; refusing to allocate"
        )

    storage = "tiledimage" if flags & _FLAG_TILED else "scanlineimage"
    if "type" in raw:
        storage = typed("type", "string").decode("utf-8", "replace")
    if storage.startswith("deep") or flags & _FLAG_DEEP:
        cur.fail("deep (multi-sample) images are not supported; a reference needs flat R, G, B")
    if storage not in ("scanlineimage", "tiledimage"):
        cur.fail(f"damaged header: unknown part type {storage!r}")
    if storage == "tiledimage":
        if "tiles" not in raw:
            cur.fail("damaged header: tiled image without a 'tiles' attribute")
        tiles = _decode_value("tiledesc", typed("tiles", "tiledesc", 9))
        if tiles["x_size"] * tiles["y_size"] * len(channels) > MAX_VALUES:
            cur.fail(f"header claims tiles of {tiles['x_size']}x{tiles['y_size']} pixels; refusing to allocate")
        chunks, needed = _tiled_chunk_count(width, height, tiles, path)
    else:
        lines = _LINES_PER_CHUNK[comp]
        chunks = needed = None if lines is None else -(-height // lines)
    if multipart:
        if "chunkCount" not in raw:
            cur.fail("damaged header: multi-part file without 'chunkCount'")
        (declared,) = struct.unpack("<i", typed("chunkCount", "int", 4))
        if declared < 0 or (chunks is not None and declared != chunks):
            cur.fail(f"damaged header: chunkCount {declared} disagrees with the data window (expected {chunks})")
        chunks = declared
        needed = declared if needed is None else min(needed, declared)
    if chunks is None:
        cur.fail(f"compression {_COMPRESSION_NAMES[comp]} in a single-part file is not supported")

    views = ()
    if "multiView" in raw:
        views = _decode_value("stringvector", raw["multiView"][1])
    attrs = {k: _decode_value(t, d) for k, (t, d) in raw.items() if k != "channels"}
    name = attrs.get("name") if isinstance(attrs.get("name"), str) else None
    part = PartHeader(index, name, storage, _COMPRESSION_NAMES[comp], channels, dw, dsp, tuple(views), attrs)
    return part, (chunks, needed)


def _check_chunks(buf, table_pos, parts_chunks, size, multipart, path):
    """Check the offset tables: every chunk must start and end inside the file."""
    # The numpy views of the memory map must be gone before it closes, so the
    # checks return a message and the caller raises.
    msg = _chunk_problem(buf, table_pos, parts_chunks, size, multipart)
    if msg:
        raise ExrError(f"{path}: {msg}")


def _chunk_problem(buf, table_pos, parts_chunks, size, multipart):
    total = sum(c for _, (c, _n) in parts_chunks)
    table_end = table_pos + 8 * total
    if table_end > size:
        return f"truncated: the offset table needs {table_end} bytes but the file has {size}"
    pos = table_pos
    for part, (count, needed) in parts_chunks:
        if count == 0:
            continue
        offsets = np.frombuffer(buf[pos:pos + 8 * count], dtype="<u8").astype(np.int64)
        pos += 8 * count
        prefix = (4 if multipart else 0) + (16 if part.storage == "tiledimage" else 4)
        # Only the full-resolution level is read, and lower mip levels may be left unwritten (0).
        strict = np.arange(count) < needed
        outside = (offsets < table_end) | (offsets > size - prefix - 4)
        bad = outside & (strict | (offsets != 0))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            zero = int(np.count_nonzero(offsets[bad] == 0))
            why = "is 0 (the file was not finished)" if offsets[k] == 0 else f"points to byte {int(offsets[k])}"
            return (f"truncated or damaged: chunk {k} of {count} {why}, outside the pixel data "
                    f"({table_end}..{size}); {int(bad.sum())} bad offsets, {zero} of them 0")
        for k in np.flatnonzero(strict):
            at = int(offsets[k]) + prefix
            (n_bytes,) = struct.unpack_from("<i", buf, at)
            if n_bytes < 0 or at + 4 + n_bytes > size:
                return (f"truncated: chunk {k} of {count} needs bytes up to {at + 4 + n_bytes} "
                        f"but the file has {size}")
    return None


def read_header(path):
    """Parse and check an EXR header without the OpenEXR library.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    parts : list of PartHeader

    Raises
    ------
    ExrError
        Not found, not an EXR file, truncated, damaged, unsupported (deep), or
        claiming more than :data:`MAX_VALUES` pixel values.
    """
    path = Path(path)
    if not path.exists():
        raise ExrError(f"{path}: file not found")
    if not path.is_file():
        raise ExrError(f"{path}: not a regular file")
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        if size < 8:
            raise ExrError(f"{path}: not an OpenEXR file (only {size} bytes)")
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            magic, version = struct.unpack_from("<ii", buf, 0)
            if magic != MAGIC:
                raise ExrError(
                    f"{path}: not an OpenEXR file (magic number {bytes(buf[:4])!r}, expected 76 2f 31 01)"
                )
            if version & 0xFF != 2:
                raise ExrError(f"{path}: unsupported OpenEXR version {version & 0xFF} (expected 2)")
            flags = version & ~0xFF
            if flags & ~(_FLAG_TILED | _FLAG_LONG_NAMES | _FLAG_DEEP | _FLAG_MULTIPART):
                raise ExrError(f"{path}: damaged header: unknown version flags {flags:#x}")
            multipart = bool(flags & _FLAG_MULTIPART)
            if multipart and flags & _FLAG_TILED:
                raise ExrError(f"{path}: damaged header: both the tiled and the multi-part flag are set")
            cur = _Cursor(buf, 8, size, path)
            parts_chunks = []
            while True:
                got = _parse_part(cur, len(parts_chunks), flags, multipart)
                if got is None:
                    break
                parts_chunks.append(got)
                if not multipart:
                    break
            if not parts_chunks:
                raise ExrError(f"{path}: damaged header: a multi-part file with no parts")
            _check_chunks(buf, cur.pos, parts_chunks, size, multipart, path)
    return [p for p, _ in parts_chunks]

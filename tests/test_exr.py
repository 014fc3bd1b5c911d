"""Reference EXR files: exact round trip, user files, and a clear error for every kind of bad file."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from oracle import Reference
from oracle.io.exr import (
    FORMAT,
    MAX_VALUES,
    ExrError,
    inspect_exr,
    read_header,
    read_reference,
    write_reference,
)

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openexr-images"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"third-party EXR data not found at {DATA}")

H, W = 6, 9


def full_reference(seed=0):
    rng = np.random.default_rng(seed)
    rad = rng.random((H, W, 3), dtype=np.float32) * 10
    # Values that a lossy path would change: denormal, negative zero, huge, tiny.
    rad[0, 0] = [np.float32(1e-40), np.float32(-0.0), np.float32(3e38)]
    rad[0, 1] = [np.nextafter(np.float32(1), np.float32(2)), 1e-30, 123456.789]
    ids = rng.integers(0, 2**32, (H, W), dtype=np.uint64).astype(np.uint32)
    ids[0, :3] = [0, 2**24 + 1, 2**32 - 1]
    return Reference(
        radiance=rad,
        ids=ids,
        lines=rng.random((H, W)) > 0.5,
        depth=rng.random((H, W), dtype=np.float32) * 100,
        normal=rng.standard_normal((H, W, 3)).astype(np.float32),
        halves=rng.random((2, H, W, 3), dtype=np.float32),
        meta={"scene": "cornell", "spp": 64, "seed": 7, "renderer": "mitsuba 3.9.1", "scale": 3,
              "resolution": [W, H], "quality": "ci"},
    )


def write_raw(path, channels, header=None):
    """Write channels straight through OpenEXR (no toolkit code), for crafted user files."""
    hdr = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    hdr.update(header or {})
    with OpenEXR.File(hdr, dict(channels)) as f:
        f.write(str(path))
    return path


def rgb(value=0.5, shape=(H, W), dtype=np.float32):
    return {c: np.full(shape, value, dtype) for c in "RGB"}


# ---------------------------------------------------------------------------------------------
# Round trip
# ---------------------------------------------------------------------------------------------
def test_round_trip_every_channel_bit_exact(tmp_path):
    ref = full_reference()
    path = write_reference(tmp_path / "ref.exr", ref)
    back = read_reference(path)
    for name in ("radiance", "depth", "normal", "halves"):
        got, want = getattr(back, name), getattr(ref, name)
        assert got.dtype == np.float32
        np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32), err_msg=name)
    assert back.ids.dtype == np.uint32
    np.testing.assert_array_equal(back.ids, ref.ids)
    assert back.ids[0, 2] == 2**32 - 1 and back.ids[0, 1] == 2**24 + 1
    np.testing.assert_array_equal(back.lines, ref.lines)
    assert back.meta == ref.meta
    assert back.digest() == ref.digest()


def test_header_holds_format_and_readable_metadata(tmp_path):
    path = write_reference(tmp_path / "ref.exr", full_reference())
    attrs = read_header(path)[0].attributes
    assert attrs["dcm.format"] == FORMAT
    assert attrs["dcm.scene"] == "cornell"
    assert attrs["dcm.spp"] == "64"
    names = {c.name: c.pixel_type for c in read_header(path)[0].channels}
    assert names["id"] == "uint" and names["R"] == "float" and names["line"] == "half"
    assert {"N.X", "N.Y", "N.Z", "Z", "half0.R", "half1.B"} <= set(names)


def test_optional_layers_absent_read_back_as_none(tmp_path):
    ref = Reference(radiance=np.ones((3, 4, 3), np.float32), meta={})
    back = read_reference(write_reference(tmp_path / "min.exr", ref))
    assert back.ids is None and back.lines is None and back.depth is None
    assert back.normal is None and back.halves is None and back.meta == {}
    assert set(c.name for c in read_header(tmp_path / "min.exr")[0].channels) == {"R", "G", "B"}


def test_write_is_atomic_and_leaves_no_temp_files(tmp_path):
    path = tmp_path / "ref.exr"
    write_reference(path, full_reference(0))
    write_reference(path, full_reference(1))
    np.testing.assert_array_equal(read_reference(path).ids, full_reference(1).ids)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.exr"]
    bad = Reference(radiance=np.ones((2, 2, 3), np.float32), meta={"x": object()})
    with pytest.raises(ValueError, match="ref.meta"):
        write_reference(path, bad)
    np.testing.assert_array_equal(read_reference(path).ids, full_reference(1).ids)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.exr"]


def test_write_refuses_missing_directory(tmp_path):
    with pytest.raises(ExrError, match="does not exist"):
        write_reference(tmp_path / "nope" / "ref.exr", full_reference())


# ---------------------------------------------------------------------------------------------
# User files that must load
# ---------------------------------------------------------------------------------------------
def test_half_rgb_is_converted_to_float32(tmp_path):
    vals = np.linspace(-2, 60000, H * W).reshape(H, W).astype(np.float16)
    path = write_raw(tmp_path / "half.exr", {"R": vals, "G": vals, "B": vals})
    ref = read_reference(path)
    assert ref.radiance.dtype == np.float32
    np.testing.assert_array_equal(ref.radiance[..., 1], vals.astype(np.float32))
    assert ref.ids is None and ref.lines is None


def test_rgb_from_a_single_layer_and_float_ids(tmp_path):
    chans = {f"beauty.{c}": np.full((H, W), k + 1, np.float32) for k, c in enumerate("RGB")}
    chans["id"] = np.arange(H * W, dtype=np.float32).reshape(H, W)
    chans["line"] = np.eye(H, W, dtype=np.uint32)
    ref = read_reference(write_raw(tmp_path / "layer.exr", chans))
    np.testing.assert_array_equal(ref.radiance[0, 0], [1, 2, 3])
    np.testing.assert_array_equal(ref.ids, np.arange(H * W, dtype=np.uint32).reshape(H, W))
    np.testing.assert_array_equal(ref.lines, np.eye(H, W, dtype=bool))


def test_luminance_only_reads_as_grey(tmp_path):
    y = np.arange(H * W, dtype=np.float32).reshape(H, W)
    ref = read_reference(write_raw(tmp_path / "y.exr", {"Y": y}))
    for k in range(3):
        np.testing.assert_array_equal(ref.radiance[..., k], y)


def test_multi_part_uses_the_part_with_rgb(tmp_path):
    p0 = OpenEXR.Part({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                      {"Z": np.zeros((H, W), np.float32)}, name="depth")
    chans = rgb(0.25)
    chans["id"] = np.full((H, W), 7, np.uint32)
    p1 = OpenEXR.Part({"compression": OpenEXR.PIZ_COMPRESSION, "type": OpenEXR.scanlineimage}, chans, name="beauty")
    with OpenEXR.File([p0, p1]) as f:
        f.write(str(tmp_path / "mp.exr"))
    parts = read_header(tmp_path / "mp.exr")
    assert [p.name for p in parts] == ["depth", "beauty"]
    ref = read_reference(tmp_path / "mp.exr")
    np.testing.assert_array_equal(ref.radiance, np.full((H, W, 3), 0.25, np.float32))
    assert (ref.ids == 7).all()


def test_tiled_file(tmp_path):
    tiles = OpenEXR.TileDescription()
    tiles.xSize, tiles.ySize, tiles.mode = 4, 4, OpenEXR.ONE_LEVEL
    hdr = {"type": OpenEXR.tiledimage, "tiles": tiles}
    vals = np.arange(H * W, dtype=np.float32).reshape(H, W)
    path = write_raw(tmp_path / "tiled.exr", {"R": vals, "G": vals * 2, "B": vals * 3}, hdr)
    assert read_header(path)[0].storage == "tiledimage"
    np.testing.assert_array_equal(read_reference(path).radiance[..., 2], vals * 3)


# ---------------------------------------------------------------------------------------------
# Bad files: one clear ExrError naming the file and the problem
# ---------------------------------------------------------------------------------------------
def test_not_found(tmp_path):
    with pytest.raises(ExrError, match=r"missing\.exr: file not found"):
        read_reference(tmp_path / "missing.exr")


@pytest.mark.parametrize("content", [b"", b"P3\n", b"this is a text file, not an image\n" * 4])
def test_not_an_exr(tmp_path, content):
    path = tmp_path / "fake.exr"
    path.write_bytes(content)
    with pytest.raises(ExrError, match=r"fake\.exr: not an OpenEXR file"):
        read_reference(path)


def test_wrong_version(tmp_path):
    path = write_reference(tmp_path / "v.exr", full_reference())
    data = bytearray(path.read_bytes())
    data[4] = 3
    path.write_bytes(bytes(data))
    with pytest.raises(ExrError, match="unsupported OpenEXR version 3"):
        read_reference(path)


@pytest.mark.parametrize("where", ["header", "offset table", "first chunk", "last byte"])
def test_truncated(tmp_path, where):
    full = write_reference(tmp_path / "full.exr", full_reference()).read_bytes()
    table = _table_start(full)
    first_chunk = struct.unpack_from("<Q", full, table)[0]
    cut = {"header": full.index(b"dcm.meta"), "offset table": table + 4,
           "first chunk": first_chunk + 10, "last byte": len(full) - 1}[where]
    path = tmp_path / "cut.exr"
    path.write_bytes(full[:cut])
    with pytest.raises(ExrError, match=r"cut\.exr: truncated"):
        read_reference(path)


def _table_start(data):
    """Byte offset of the chunk offset table of a single-part file (just after the header)."""
    pos = 8
    while data[pos] != 0:
        pos = data.index(b"\0", pos) + 1  # name
        pos = data.index(b"\0", pos) + 1  # type
        (size,) = struct.unpack_from("<i", data, pos)
        pos += 4 + size
    return pos + 1


def test_unfinished_offset_table_is_reported(tmp_path):
    data = bytearray(write_reference(tmp_path / "f.exr", full_reference()).read_bytes())
    start = _table_start(data)
    data[start:start + 8] = bytes(8)
    path = tmp_path / "zero.exr"
    path.write_bytes(bytes(data))
    with pytest.raises(ExrError, match=r"zero\.exr: truncated or damaged: chunk 0 .* is 0"):
        read_reference(path)


def test_no_rgb_channels(tmp_path):
    path = write_raw(tmp_path / "depth.exr", {"Z": np.zeros((H, W), np.float32), "id": np.zeros((H, W), np.uint32)})
    with pytest.raises(ExrError, match=r"depth\.exr: no RGB channels \(has Z, id\)"):
        read_reference(path)


def test_two_rgb_layers_are_ambiguous(tmp_path):
    chans = {f"{lay}.{c}": np.zeros((H, W), np.float32) for lay in ("a", "b") for c in "RGB"}
    with pytest.raises(ExrError, match="several RGB layers"):
        read_reference(write_raw(tmp_path / "two.exr", chans))


def test_luminance_chroma_with_one_chroma_channel_is_refused(tmp_path):
    y = np.ones((H, W), np.float32)
    path = write_raw(tmp_path / "yc.exr", {"Y": y, "RY": y * 0})
    with pytest.raises(ExrError, match=r"yc\.exr: luminance/chroma image with only one of RY, BY"):
        read_reference(path)


def _patch_channel_sampling(path, channel, xs, ys):
    data = bytearray(path.read_bytes())
    at = data.index(b"chlist\0") + len(b"chlist\0") + 4
    pos = at
    while data[pos] != 0:
        end = data.index(b"\0", pos)
        name = bytes(data[pos:end]).decode()
        if name == channel:
            struct.pack_into("<ii", data, end + 1 + 8, xs, ys)
        pos = end + 1 + 16
    path.write_bytes(bytes(data))


def test_channel_sizes_that_disagree(tmp_path):
    chans = rgb()
    chans["id"] = np.zeros((H, W), np.uint32)
    path = write_raw(tmp_path / "sub.exr", chans, {"compression": OpenEXR.NO_COMPRESSION})
    _patch_channel_sampling(path, "id", 2, 2)
    assert [(c.name, c.x_sampling) for c in read_header(path)[0].channels if c.name == "id"] == [("id", 2)]
    with pytest.raises(ExrError, match=r"sub\.exr: channel sizes disagree: 'id' is subsampled 2x2 \(5x3\) but the image is 9x6"):
        read_reference(path)


def test_incomplete_layer(tmp_path):
    chans = rgb()
    chans["N.X"] = np.zeros((H, W), np.float32)
    with pytest.raises(ExrError, match="incomplete layer: has N.X but not N.Y, N.Z"):
        read_reference(write_raw(tmp_path / "n.exr", chans))


def test_non_integer_float_ids_are_refused(tmp_path):
    chans = rgb()
    chans["id"] = np.full((H, W), 1.5, np.float32)
    with pytest.raises(ExrError, match=f"'id' has {H * W} values that are not non-negative integers"):
        read_reference(write_raw(tmp_path / "fid.exr", chans))


def test_header_claiming_a_huge_image_is_refused_before_allocation(tmp_path):
    path = write_raw(tmp_path / "huge.exr", rgb(), {"compression": OpenEXR.NO_COMPRESSION})
    data = bytearray(path.read_bytes())
    at = data.index(b"dataWindow\0box2i\0") + len(b"dataWindow\0box2i\0") + 4
    struct.pack_into("<4i", data, at, 0, 0, 2**20, 2**20)
    path.write_bytes(bytes(data))
    with pytest.raises(ExrError, match=f"huge\\.exr: header claims .* more than the limit of {MAX_VALUES}"):
        read_reference(path)


def test_nonfinite_radiance_is_refused_with_counts(tmp_path):
    chans = rgb()
    chans["R"][0, 0] = np.nan
    chans["G"][1, 1] = np.nan
    chans["B"][1, 1] = np.inf
    chans["B"][2, 2] = -np.inf
    path = write_raw(tmp_path / "nan.exr", chans)
    with pytest.raises(ExrError, match=rf"nan\.exr: radiance has non-finite values \(2 NaN, 2 Inf, in 3 of {H * W} pixels\)"):
        read_reference(path)
    ref = read_reference(path, allow_nonfinite=True)
    assert ref.nonfinite_count() == 4
    info = inspect_exr(path)
    assert info["radiance_nonfinite"] == {"nan": 2, "inf": 2, "pixels": 3}


def test_inspect_reports_channels_ranges_and_metadata(tmp_path):
    ref = full_reference()
    info = inspect_exr(write_reference(tmp_path / "ref.exr", ref))
    assert info["size"] == (H, W)
    by_name = {c["name"]: c for c in info["channels"]}
    assert by_name["id"]["type"] == "uint" and by_name["id"]["max"] == 2**32 - 1 and by_name["id"]["min"] == 0
    np.testing.assert_allclose(by_name["Z"]["max"], ref.depth.max())
    np.testing.assert_allclose(by_name["R"]["min"], ref.radiance[..., 0].min())
    assert by_name["line"]["min"] == 0 and by_name["line"]["max"] == 1
    assert info["metadata"]["scene"] == "cornell" and info["metadata"]["spp"] == 64
    assert info["radiance_nonfinite"]["pixels"] == 0


# ---------------------------------------------------------------------------------------------
# Third-party files (skipped when ../shared/data is absent)
# ---------------------------------------------------------------------------------------------
@needs_data
@pytest.mark.parametrize("name", ["ScanLines/Desk.exr", "ScanLines/MtTamWest.exr", "ScanLines/Tree.exr",
                                  "Tiles/GoldenGate.exr", "TestImages/GrayRampsDiagonal.exr",
                                  "TestImages/stripes.exr"])
def test_photographs_load_as_rgb_only_references(name):
    ref = read_reference(DATA / name)
    assert ref.radiance.dtype == np.float32 and ref.radiance.ndim == 3
    assert ref.ids is None and ref.lines is None and ref.halves is None
    assert np.isfinite(ref.radiance).all() and ref.radiance.max() > 0


@needs_data
def test_photograph_matches_the_library_decode():
    ref = read_reference(DATA / "ScanLines" / "Desk.exr")
    with OpenEXR.File(str(DATA / "ScanLines" / "Desk.exr"), separate_channels=True) as f:
        g = f.channels()["G"].pixels
    assert ref.shape == (874, 644)
    np.testing.assert_array_equal(ref.radiance[..., 1], g.astype(np.float32))


@needs_data
def test_bright_rings_nan_inf_is_refused_with_counts():
    with pytest.raises(ExrError, match=r"BrightRingsNanInf\.exr: radiance has non-finite values \(6 NaN, 12 Inf"):
        read_reference(DATA / "TestImages" / "BrightRingsNanInf.exr")
    assert read_reference(DATA / "TestImages" / "BrightRingsNanInf.exr", allow_nonfinite=True).nonfinite_count() == 18


@needs_data
def test_all_half_values_is_refused_as_nonfinite():
    with pytest.raises(ExrError, match="non-finite values"):
        read_reference(DATA / "TestImages" / "AllHalfValues.exr")


@needs_data
def test_garden_is_luminance_only_and_reads_as_grey():
    # The stored Garden.exr has a single Y channel (no RY/BY chroma), so grey RGB is exact.
    assert [c.name for c in read_header(DATA / "LuminanceChroma" / "Garden.exr")[0].channels] == ["Y"]
    ref = read_reference(DATA / "LuminanceChroma" / "Garden.exr")
    np.testing.assert_array_equal(ref.radiance[..., 0], ref.radiance[..., 2])
    assert ref.shape == (493, 874)


@needs_data
def test_beachball_multiview_uses_the_default_view():
    path = DATA / "Beachball" / "singlepart.0001.exr"
    ref = read_reference(path)
    assert read_header(path)[0].views == ("right", "left")
    with OpenEXR.File(str(path), separate_channels=True) as f:
        right_r = f.channels()["R"].pixels.astype(np.float32)
    np.testing.assert_array_equal(ref.radiance[..., 0], right_r)
    assert ref.depth is not None and ref.ids is None


@needs_data
def test_single_channel_file_has_no_rgb():
    with pytest.raises(ExrError, match=r"WideFloatRange\.exr: no RGB channels \(has G\)"):
        read_reference(DATA / "TestImages" / "WideFloatRange.exr")


DAMAGED = sorted(p for p in (DATA / "Damaged").glob("*") if p.name != "README.rst") if DATA.is_dir() else []


@needs_data
@pytest.mark.parametrize("path", DAMAGED, ids=[p.name[:48] for p in DAMAGED])
def test_damaged_headers_are_refused_by_the_pure_python_check(path):
    # In-process on purpose: only the header parser runs, the library never sees these files.
    # The CLI test in test_inspect.py runs each one through the whole reader in a bounded subprocess.
    with pytest.raises(ExrError, match=str(path.name)):
        read_header(path)
    assert os.path.getsize(path) < 2**22


def test_library_failures_become_one_error_and_print_nothing(tmp_path, capfd):
    # The bindings write only level 0 of a mip-mapped file and leave the other chunk offsets 0;
    # the library then refuses the file and prints a warning on stdout. Either outcome must be
    # clean: the right pixels, or one ExrError carrying the library's words; nothing printed.
    tiles = OpenEXR.TileDescription()
    tiles.xSize, tiles.ySize, tiles.mode = 4, 4, OpenEXR.MIPMAP_LEVELS
    vals = np.arange(12 * 18, dtype=np.float32).reshape(12, 18)
    path = write_raw(tmp_path / "mip.exr", {"R": vals, "G": vals, "B": vals}, {"type": OpenEXR.tiledimage, "tiles": tiles})
    capfd.readouterr()
    try:
        ref = read_reference(path)
    except ExrError as exc:
        assert str(exc).startswith(f"{path}: ")
    else:
        np.testing.assert_array_equal(ref.radiance[..., 0], vals)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


FUZZ_SCRIPT = r"""
import sys, numpy as np
from pathlib import Path
from oracle.io.exr import ExrError, read_reference
base = Path(sys.argv[1]).read_bytes()
rng = np.random.default_rng(int(sys.argv[2]))
out = Path(sys.argv[3])
kinds = set()
for i in range(int(sys.argv[4])):
    b = bytearray(base)
    for _ in range(int(rng.integers(1, 8))):
        b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
    if rng.random() < 0.2:
        b = b[: int(rng.integers(0, len(b)))]
    out.write_bytes(bytes(b))
    try:
        read_reference(out, allow_nonfinite=True)
        kinds.add("ok")
    except ExrError as exc:
        assert str(exc).startswith(str(out) + ": "), exc
        kinds.add("error")
print(" ".join(sorted(kinds)))
"""


@pytest.mark.parametrize("compression", ["NO_COMPRESSION", "ZIP_COMPRESSION", "PIZ_COMPRESSION"])
def test_mutated_files_never_crash(tmp_path, compression):
    """Seeded byte mutations and truncations of a valid file: a reference or an ExrError, never a crash."""
    import resource
    import subprocess
    import sys

    rng = np.random.default_rng(0)
    chans = {c: rng.random((20, 30), dtype=np.float32) for c in "RGB"}
    chans["id"] = rng.integers(0, 9, (20, 30)).astype(np.uint32)
    base = write_raw(tmp_path / "base.exr", chans, {"compression": getattr(OpenEXR, compression)})
    limit = 4 << 30
    proc = subprocess.run(
        [sys.executable, "-c", FUZZ_SCRIPT, str(base), "1", str(tmp_path / "m.exr"), "150"],
        cwd=Path(__file__).resolve().parents[1], capture_output=True, text=True, timeout=120,
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (limit, limit)),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    kinds = proc.stdout.split()
    assert "error" in kinds and set(kinds) <= {"error", "ok"}

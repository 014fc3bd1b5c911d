"""``dcm-bench inspect`` and the display helpers it uses (id colours, lines; the tone map is tests/test_tonemap.py)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from bench.cli import main
from bench.measure.tonemap import srgb8
from bench.show.inspection import id_colours, lines_image
from oracle import Reference
from oracle.io.exr import write_reference

REPO = Path(__file__).resolve().parents[1]
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "openexr-images"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"third-party EXR data not found at {DATA}")


def small_reference():
    rad = np.zeros((6, 8, 3), np.float32)
    rad[:, 4:] = [1.0, 0.5, 0.25]
    ids = np.zeros((6, 8), np.uint32)
    ids[:, 4:] = 7
    ids[0, 0] = 2**32 - 1
    lines = np.zeros((6, 8), bool)
    lines[:, 4] = True
    return Reference(radiance=rad, ids=ids, lines=lines, meta={"scene": "toy", "spp": 2})


# ---------------------------------------------------------------------------------------------
# Display helpers
# ---------------------------------------------------------------------------------------------
def test_id_colours_are_stable_distinct_and_never_black():
    ids = np.arange(200, dtype=np.uint32).reshape(10, 20)
    col = id_colours(ids)
    assert col.dtype == np.uint8 and col.shape == (10, 20, 3) and col.min() >= 48
    assert len({tuple(c) for c in col.reshape(-1, 3)}) == 200
    np.testing.assert_array_equal(id_colours(ids[::-1]), col[::-1])
    np.testing.assert_array_equal(id_colours(np.array([[2**32 - 1]], np.uint32)).shape, (1, 1, 3))
    with pytest.raises(ValueError, match="ids must be"):
        id_colours(np.zeros((2, 2), np.float32))


def test_lines_image():
    lines = np.eye(3, dtype=bool)
    out = lines_image(lines)
    np.testing.assert_array_equal(out[..., 0], lines * 255)
    assert out.shape == (3, 3, 3) and out.dtype == np.uint8


# ---------------------------------------------------------------------------------------------
# The command, in-process
# ---------------------------------------------------------------------------------------------
def test_inspect_prints_and_writes_three_pngs(tmp_path, monkeypatch, capsys):
    ref = small_reference()
    path = write_reference(tmp_path / "toy.exr", ref)
    monkeypatch.chdir(tmp_path)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "6 rows x 8 cols" in out
    assert "radiance    from R, G, B\n" in out
    assert "id " in out and "4294967295" in out
    assert "0 NaN, 0 Inf" in out and "scene=toy" in out
    for tag in ("rgb", "ids", "lines"):
        assert f"wrote {tmp_path / f'toy_{tag}.png'}" in out
    rgb = np.asarray(Image.open(tmp_path / "toy_rgb.png"))
    ids = np.asarray(Image.open(tmp_path / "toy_ids.png"))
    lines = np.asarray(Image.open(tmp_path / "toy_lines.png"))
    assert rgb.shape == ids.shape == lines.shape == (6, 8, 3)
    np.testing.assert_array_equal(rgb[:, :4], 0)
    # The report's tone map: Y99 of the lit half, Y = 0.58825, becomes white; red clips at 1 / 0.58825 > 1.
    np.testing.assert_array_equal(rgb[:, 4:], srgb8(ref.radiance[:, 4:], exposure=1 / 0.58825))
    assert (rgb[:, 4:, 0] == 255).all() and (rgb[:, 4:, 0] > rgb[:, 4:, 2]).all()
    np.testing.assert_array_equal(ids, id_colours(ref.ids))
    np.testing.assert_array_equal(lines[..., 1] > 0, ref.lines)


def test_inspect_prefix_option_and_no_png(tmp_path, capsys):
    path = write_reference(tmp_path / "toy.exr", Reference(radiance=np.ones((3, 3, 3), np.float32)))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    assert main(["inspect", str(path), "-o", str(out_dir / "p"), "--exposure", "0.5"]) == 0
    assert sorted(p.name for p in out_dir.iterdir()) == ["p_rgb.png"]  # no ids, no lines in this file
    assert "exposure    0.5" in capsys.readouterr().out
    assert main(["inspect", str(path), "-o", str(out_dir)]) == 0
    assert (out_dir / "toy_rgb.png").exists()
    assert main(["inspect", str(path), "--no-png", "-o", str(tmp_path / "none")]) == 0
    assert not list(tmp_path.glob("none*"))


def test_pngs_go_into_cwd_not_beside_the_input(tmp_path, monkeypatch, capsys):
    src = tmp_path / "data"
    src.mkdir()
    write_reference(src / "toy.exr", small_reference())  # a writable folder: still left alone
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    assert main(["inspect", str(src / "toy.exr")]) == 0
    assert sorted(p.name for p in cwd.iterdir()) == ["toy_ids.png", "toy_lines.png", "toy_rgb.png"]
    assert sorted(p.name for p in src.iterdir()) == ["toy.exr"]
    assert f"wrote {cwd / 'toy_rgb.png'}" in capsys.readouterr().out


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_bad_exposure_is_one_error_line(tmp_path, capsys, value):
    path = write_reference(tmp_path / "toy.exr", small_reference())
    assert main(["inspect", str(path), f"--exposure={value}", "-o", str(tmp_path / "p")]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == f"dcm-bench: error: --exposure: expected a positive finite number, got {float(value):g}\n"
    assert not list(tmp_path.glob("p_*"))


def test_unreadable_file_gives_one_error_line(tmp_path, capsys):
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an image at all")
    assert main(["inspect", str(bad)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == f"dcm-bench: error: {bad}: not an OpenEXR file (magic number b'not ', expected 76 2f 31 01)\n"
    assert main(["inspect", str(tmp_path / "missing.exr")]) == 2
    assert capsys.readouterr().err == f"dcm-bench: error: {tmp_path / 'missing.exr'}: file not found\n"


def test_nonfinite_file_is_inspected_with_counts(tmp_path, monkeypatch, capsys):
    rad = np.ones((4, 4, 3), np.float32)
    rad[0, 0, 0] = np.nan
    rad[1, 1] = np.inf
    path = write_reference(tmp_path / "nan.exr", Reference(radiance=rad))
    monkeypatch.chdir(tmp_path)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "1 NaN, 3 Inf radiance values in 2 pixels (samplers refuse this file)" in out
    assert "exposure    1\n" in out  # the exposure ignores the non-finite pixels
    png = np.asarray(Image.open(tmp_path / "nan_rgb.png"))
    np.testing.assert_array_equal(png[1, 1], [255, 255, 255])
    np.testing.assert_array_equal(png[0, 0], [0, 255, 255])


# ---------------------------------------------------------------------------------------------
# The command in a bounded subprocess, on real files and the damaged corpus
# ---------------------------------------------------------------------------------------------
MEMORY_LIMIT = 4 << 30  # address space; a reader that believed a fuzzed header would exceed it


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def run_cli(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "bench.cli", *args], cwd=cwd, env=env, capture_output=True, text=True,
        timeout=60, preexec_fn=_limit_memory,
    )


DAMAGED = sorted(p for p in (DATA / "Damaged").glob("*") if p.name != "README.rst") if DATA.is_dir() else []


@pytest.mark.slow
@needs_data
@pytest.mark.parametrize("path", DAMAGED, ids=[p.name[:48] for p in DAMAGED])
def test_damaged_corpus_one_clear_line_no_crash(path, tmp_path):
    proc = run_cli(["inspect", str(path)], cwd=tmp_path)
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])  # negative would be a signal (crash)
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr[-2000:]
    assert lines[0].startswith(f"dcm-bench: error: {path}: ")
    assert len(lines[0]) > len(f"dcm-bench: error: {path}: ") + 10
    assert not list(tmp_path.iterdir())


@pytest.mark.slow
@needs_data
@pytest.mark.parametrize("name", ["ScanLines/Desk.exr", "Tiles/GoldenGate.exr", "Beachball/singlepart.0001.exr",
                                  "LuminanceChroma/Garden.exr", "TestImages/BrightRingsNanInf.exr"])
def test_real_files_inspect_into_cwd(name, tmp_path):
    proc = run_cli(["inspect", str(DATA / name)], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-2000:]
    stem = Path(name).stem
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"{stem}_rgb.png"]
    assert "channels" in proc.stdout and "non-finite" in proc.stdout
    assert not list((DATA / name).parent.glob("*.png"))


YC = ["Flowers.exr", "MtTamNorth.exr", "StarField.exr"]


@needs_data
@pytest.mark.parametrize("name", YC)
def test_luminance_chroma_files_inspect_in_colour(name, tmp_path, monkeypatch, capsys):
    # These crashed with KeyError: 'R' (the reader names Y, RY, BY for them) and exited 3.
    path = DATA / "LuminanceChroma" / name
    monkeypatch.chdir(tmp_path)
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "  radiance    from Y, RY, BY (luminance/chroma, converted to RGB)\n" in out
    png = tmp_path / f"{path.stem}_rgb.png"
    assert f"wrote {png}" in out and sorted(tmp_path.iterdir()) == [png]
    rgb = np.asarray(Image.open(png)).astype(int)
    assert rgb.shape[2] == 3 and (rgb[..., 0] != rgb[..., 2]).mean() > 0.05  # colour, not grey

"""The HTML report: its content, that it is self-contained, and that it works in a real headless Chromium.

The browser is driven over the DevTools protocol with a minimal stdlib
websocket client (below), so console errors, uncaught exceptions and failed
loads are all seen, and the controls are used the way a person would.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import socket
import struct
import subprocess
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from _fake_run import make_fake_run
from PIL import Image

from bench.show import plots

from bench.store import results, rundir
from bench.cli import main
from bench.measure.metrics import METRIC_COLUMNS
from bench.show.report import leaderboard_html, metric_table, png_data_url, write_report

# Debian's chromium, which .ci/setup installs; another binary can be named in DCM_BENCH_CHROMIUM.
CHROMIUM = Path(os.environ.get("DCM_BENCH_CHROMIUM", "/usr/bin/chromium"))
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    lay = make_fake_run(tmp_path_factory.mktemp("run") / "r", scenes=("tiny", "second"),
                        samplers=("dcm", "stratified", "random"), error_rows=1)
    write_report(lay.root, metrics=["rel_l1", "psnr"])
    return lay


def _page_data(page):
    m = re.search(r'<script type="application/json" id="report-data">(.*?)</script>', page, re.S)
    return json.loads(m.group(1).replace("<\\/", "</"))


def test_png_data_url_round_trips():
    img = (np.arange(2 * 3 * 3).reshape(2, 3, 3) * 9).astype(np.uint8)
    url = png_data_url(img)
    assert url.startswith("data:image/png;base64,")
    with Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))) as im:
        np.testing.assert_array_equal(np.asarray(im), img)
    mask = np.array([[True, False], [False, True]])
    with Image.open(io.BytesIO(base64.b64decode(png_data_url(mask).split(",", 1)[1]))) as im:
        np.testing.assert_array_equal(np.asarray(im.convert("L")) > 0, mask)
    with pytest.raises(ValueError, match="image: expected bool or uint8"):
        png_data_url(np.zeros((2, 2), np.float32))


def test_error_map_png_is_magma_clipped_at_vmax():
    from matplotlib import colormaps

    from bench.show.report import _error_png

    url = _error_png(np.array([[0.0, 0.25, 0.5, 3.0]], np.float32), 0.5)
    with Image.open(io.BytesIO(base64.b64decode(url.split(",", 1)[1]))) as im:
        rgb = np.asarray(im.convert("RGB"))[0].astype(float)
    expect = np.asarray(colormaps["magma"]([0.0, 128 / 255, 1.0, 1.0])[:, :3]) * 255
    np.testing.assert_allclose(rgb, expect, atol=1.0)


def test_metric_table_means_best_and_floor(run):
    rows = results.read_results(run.root)
    floor = rundir.read_references(run.root)["tiny"]["floor"]
    table = metric_table(rows, scene="tiny", floor=floor)
    assert table["metrics"] == list(METRIC_COLUMNS)
    assert table["floor"][table["metrics"].index("psnr")] == 52.0
    assert [(r["checkpoint_pct"], r["sampler"]) for r in table["rows"][:3]] == [
        (2.0, "dcm"), (2.0, "stratified"), (2.0, "random")]
    j, k = table["metrics"].index("rel_l1"), table["metrics"].index("psnr")
    r6 = next(r for r in table["rows"] if r["checkpoint_pct"] == 6 and r["sampler"] == "random")
    hand = np.mean([r["rel_l1"] for r in results.ok_rows(rows)
                    if r["scene"] == "tiny" and r["sampler"] == "random" and r["checkpoint_pct"] == 6])
    np.testing.assert_allclose(r6["values"][j], hand)
    assert r6["seeds"] == 2
    # dcm has the smallest error by construction: best for rel L1 (lowest) and PSNR (highest).
    for r in table["rows"]:
        assert r["best"][j] == (r["sampler"] == "dcm")
        assert r["best"][k] == (r["sampler"] == "dcm")


def test_report_is_self_contained(run):
    page = run.report.read_text()
    assert page.startswith("<!doctype html>")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:|//)""", page)
    assert "url(" not in page and "@import" not in page
    srcs = re.findall(r'src="([^"]*)"', page)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)
    data = _page_data(page)
    assert [s["name"] for s in data["scenes"]] == ["tiny", "second"]
    scene = data["scenes"][0]
    assert scene["samplers"] == ["dcm", "stratified", "random"]
    assert scene["checkpoints"] == ["2", "6", "10", "50"]
    assert scene["default"] == {"sampler": "dcm", "cp": "6"}
    item = scene["items"]["random"]["10"]
    assert all(item[k].startswith("data:image/png;base64,") for k in ("out", "mask", "err"))
    with Image.open(io.BytesIO(base64.b64decode(item["mask"].split(",", 1)[1]))) as im:
        assert im.size == (72, 48)  # the sample pattern is at work-image resolution
        assert (np.asarray(im.convert("L")) == 0).sum() == item["n_evaluated"]
    assert "reference noise floor" in page
    assert "ValueError: synthetic failure" in page  # the failed run is listed
    assert page.count('class="viewer"') == 2


def test_leaderboard_is_the_first_section(run):
    page = run.report.read_text()
    assert page.index('<section class="leaderboard" id="leaderboard">') < page.index('id="scene-0"')
    assert "Leaderboard over 2 scenes" in page
    # dcm is built to be the best on both scenes: it wins both at 6% (the block shown first).
    block = re.search(r'<div class="lb" data-cp="6">(.*?)</div>', page, re.S).group(1)
    assert '<tr><td class="name">dcm</td><td class=best>2</td><td>1.00</td><td>1</td>' in block
    assert re.search(r'<div class="lb" data-cp="10" hidden>', page)


def test_shared_wins_show_two_decimals(tmp_path):
    # Three samplers of the same quality tie on both scenes: each gets a third of every win, 2/3 in all.
    lay = make_fake_run(tmp_path / "ties", scenes=("a", "b"), samplers=("random", "painter", "adaptive"),
                        checkpoints=(6,))
    block = leaderboard_html(lay.root, results.read_results(lay.results))
    wins = re.findall(r'<tr><td class="name">\w+</td><td class=best>([^<]*)</td>', block)
    assert wins == ["0.67", "0.67", "0.67"]
    assert "0.666667" not in block


def test_one_scene_has_no_leaderboard(tmp_path):
    lay = make_fake_run(tmp_path / "one", scenes=("tiny",), samplers=("dcm", "random"), seeds=1,
                        checkpoints=(6, 10))
    page = write_report(lay.root, metrics=["rel_l1"]).read_text()
    assert 'id="leaderboard"' not in page and 'id="scene-0"' in page


def test_report_without_artifacts_still_has_plots_and_tables(tmp_path):
    lay = make_fake_run(tmp_path / "r", samplers=("random",), seeds=1, checkpoints=(5, 50))
    shutil.rmtree(lay.root / "artifacts")
    out = write_report(lay.root, output=tmp_path / "elsewhere" / "page.html", metrics=["rel_l2"])
    page = out.read_text()
    assert "comparison is unavailable" in page and "<table" in page and _page_data(page) == {"scenes": []}


def test_report_rejects_bad_run_dir(tmp_path):
    with pytest.raises(ValueError, match="is not a directory"):
        write_report(tmp_path / "missing")
    lay = make_fake_run(tmp_path / "r", samplers=("random",), seeds=0, checkpoints=(5,), error_rows=1)
    with pytest.raises(ValueError, match="no successful rows"):
        write_report(lay.root)


def test_cli_report(run, tmp_path, capsys):
    out = tmp_path / "x.html"
    assert main(["report", str(run.root), "-o", str(out), "--seed", "1", "--metric", "rel_l1"]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    data = _page_data(out.read_text())
    assert data["scenes"][0]["items"]["dcm"]["6"]["seed"] == 1
    page = out.read_text()
    assert 'alt="tiny rel_l1 vs evaluated_pct"' in page and 'alt="tiny psnr vs' not in page
    assert main(["report", str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err.startswith("dcm-bench: error: run_dir:")
    assert main(["report", str(run.root), "-o", str(out), "--metric", "bogus"]) == 2
    assert "unknown metric(s) bogus" in capsys.readouterr().err
    assert main(["report", str(run.root), "-o", str(out), "--metric", "rel_l1", "--checkpoint", "6",
                 "--checkpoint", "50"]) == 0
    capsys.readouterr()
    assert _page_data(out.read_text())["scenes"][0]["checkpoints"] == ["6", "50"]
    assert main(["report", str(run.root), "-o", str(out), "--checkpoint", "7"]) == 2
    assert "7 never measured; measured: 2, 6, 10, 50" in capsys.readouterr().err


# -- the real browser ------------------------------------------------------------------------------
class DevTools:
    """A DevTools-protocol session over a minimal RFC 6455 websocket client (text frames, client-masked)."""

    def __init__(self, url, timeout=30.0):
        u = urllib.parse.urlparse(url)
        self.sock = socket.create_connection((u.hostname, u.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET {u.path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                          .encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("devtools closed during the handshake")
            head += chunk
        head, self.buf = head.split(b"\r\n\r\n", 1)
        if b" 101 " not in head.split(b"\r\n", 1)[0]:
            raise ConnectionError(f"websocket handshake refused: {head[:200]!r}")
        self.next_id = 0
        self.events = []

    def _send(self, payload, opcode=0x1):
        n = len(payload)
        head = bytearray([0x80 | opcode])
        if n < 126:
            head.append(0x80 | n)
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack(">H", n)
        else:
            head += bytes([0x80 | 127]) + struct.pack(">Q", n)
        mask = os.urandom(4)
        body = (np.frombuffer(payload, np.uint8) ^ np.resize(np.frombuffer(mask, np.uint8), n)).tobytes()
        self.sock.sendall(bytes(head) + mask + body)

    def _exact(self, n):
        while len(self.buf) < n:
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                raise ConnectionError("devtools connection closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def _message(self):
        parts = []
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            payload = self._exact(n)
            op = b0 & 0x0F
            if op == 0x8:
                raise ConnectionError("devtools sent close")
            if op == 0x9:
                self._send(payload, opcode=0xA)
                continue
            if op in (0x0, 0x1, 0x2):
                parts.append(payload)
                if b0 & 0x80:
                    return json.loads(b"".join(parts))

    def call(self, method, **params):
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params}).encode())
        while True:
            msg = self._message()
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def evaluate(self, expression):
        res = self.call("Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in res:
            raise AssertionError(f"page script failed: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression, timeout=15.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(0.05)
        raise AssertionError(f"timed out waiting for {expression}")

    def errors(self):
        out = []
        for ev in self.events:
            method, p = ev.get("method"), ev.get("params", {})
            if method == "Runtime.exceptionThrown":
                out.append(p["exceptionDetails"].get("exception", {}).get("description")
                           or p["exceptionDetails"].get("text"))
            elif method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description"))) for a in p.get("args", [])))
            elif method == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(p["entry"].get("text"))
        return out

    def console(self):
        return [" ".join(str(a.get("value")) for a in ev["params"].get("args", [])) for ev in self.events
                if ev.get("method") == "Runtime.consoleAPICalled"]


@pytest.fixture
def browser():
    # The report is checked in a real browser: a missing one is a setup error, not a pass.
    if not CHROMIUM.exists():
        raise AssertionError(f"{CHROMIUM} is not installed; run `bash .ci/setup` (it installs chromium) "
                             "or set DCM_BENCH_CHROMIUM to a Chromium binary")
    profile = tempfile.mkdtemp(prefix="dcm-report-chromium-")
    proc = subprocess.Popen([str(CHROMIUM), *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0",
                             "--window-size=1400,1000", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = Path(profile) / "DevToolsActivePort"
        end = time.monotonic() + 30
        while not (port_file.is_file() and port_file.read_text().strip()):
            if proc.poll() is not None or time.monotonic() > end:
                raise AssertionError("chromium did not open its DevTools port")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10).read())
        page = next(t for t in targets if t.get("type") == "page")
        dt = DevTools(page["webSocketDebuggerUrl"])
        for domain in ("Runtime", "Log", "Page"):
            dt.call(f"{domain}.enable")
        yield dt
        dt.sock.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(profile, ignore_errors=True)


def _open(dt, path, fragment=""):
    dt.call("Page.navigate", url=path.resolve().as_uri() + fragment)
    dt.wait_for("document.readyState === 'complete' && document.body.dataset.ready === '1'")


# A checksum of the canvas pixels in columns [x0, x1) as fractions of its width (below the label box).
CANVAS_PART = """((x0, x1) => {{ const c = document.querySelector('#viewer-0 .v-canvas');
  const a = Math.round(x0 * c.width), b = Math.round(x1 * c.width);
  const d = c.getContext('2d').getImageData(a, 30, b - a, c.height - 30).data; let s = 0;
  for (let i = 0; i < d.length; i += 4) s = (s * 31 + d[i] * 7 + d[i + 1] * 3 + d[i + 2]) % 1000000007;
  return s; }})({x0}, {x1})"""
CANVAS_SUM = CANVAS_PART.format(x0=0, x1=1)
SHOWN = "Object.assign({}, document.getElementById('viewer-0').dataset)"
SIDE_SUM = """(() => { const c = document.querySelector('#viewer-0 .v-mask');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let s = 0;
  for (let i = 0; i < d.length; i += 4) s = (s * 31 + d[i]) % 1000000007;
  return s; })()"""


def _fnv1a(text):
    h = 0x811C9DC5
    for ch in text.encode("ascii"):
        h = ((h ^ ch) * 0x01000193) & 0xFFFFFFFF
    return f"{h:08x}"


@pytest.mark.slow
def test_page_in_headless_chromium(run, browser):
    dt = browser
    _open(dt, run.report)
    assert dt.errors() == []
    shown = dt.evaluate(SHOWN)
    assert (shown["shownSampler"], shown["shownCp"], shown["shownMode"]) == ("dcm", "6", "wipe")
    assert any(line.startswith("dcm-report shown scene=tiny sampler=dcm cp=6") for line in dt.console())
    before, src_before = dt.evaluate(CANVAS_SUM), shown["shownSrcHash"]

    # Switching the sampler (as the select does) changes the shown image.
    dt.evaluate("""(() => { const s = document.querySelector('#viewer-0 .v-sampler'); s.value = 'random';
                  s.dispatchEvent(new Event('change')); })()""")
    dt.wait_for("document.getElementById('viewer-0').dataset.shownSampler === 'random'")
    after = dt.evaluate(CANVAS_SUM)
    assert after != before
    assert dt.evaluate(SHOWN)["shownSrcHash"] != src_before
    # ... and its sample pattern and error map.
    item = _page_data(run.report.read_text())["scenes"][0]["items"]["random"]["6"]
    shown = dt.evaluate(SHOWN)
    assert (shown["shownMaskHash"], shown["shownErrHash"]) == (_fnv1a(item["mask"]), _fnv1a(item["err"]))
    mask_before = dt.evaluate(SIDE_SUM)

    # The F key flips to the reference, and back.
    dt.evaluate("document.activeElement && document.activeElement.blur()")
    for flipped in ("true", "false"):
        dt.call("Input.dispatchKeyEvent", type="keyDown", key="f", code="KeyF", text="f", windowsVirtualKeyCode=70)
        dt.call("Input.dispatchKeyEvent", type="keyUp", key="f", code="KeyF", windowsVirtualKeyCode=70)
        dt.wait_for(f"document.getElementById('viewer-0').dataset.shownFlipped === '{flipped}'")
        assert dt.evaluate(SHOWN)["shownMode"] == "flip"
    # The flip button shows the reference: neither of the two approximations drawn before.
    dt.evaluate("document.querySelector('#viewer-0 .v-flip').click()")
    dt.wait_for("document.getElementById('viewer-0').dataset.shownFlipped === 'true'")
    assert dt.evaluate(CANVAS_SUM) not in (before, after)
    ref_right = dt.evaluate(CANVAS_PART.format(x0=0.6, x1=1))
    ref_left = dt.evaluate(CANVAS_PART.format(x0=0.05, x1=0.4))

    # Wipe: the approximation left of the slider, the reference right of it; moving the slider moves the split.
    dt.evaluate("""(() => { const r = document.querySelector('#viewer-0 input.v-mode[value=wipe]'); r.checked = true;
                  r.dispatchEvent(new Event('change')); })()""")
    dt.wait_for("document.getElementById('viewer-0').dataset.shownMode === 'wipe'")
    assert dt.evaluate(CANVAS_PART.format(x0=0.6, x1=1)) == ref_right
    assert dt.evaluate(CANVAS_PART.format(x0=0.05, x1=0.4)) != ref_left
    dt.evaluate("""(() => { const w = document.querySelector('#viewer-0 .v-wipe'); w.value = 0;
                  w.dispatchEvent(new Event('input')); })()""")
    assert dt.evaluate(CANVAS_PART.format(x0=0.05, x1=0.4)) == ref_left

    # The wheel zooms the canvas under the cursor.
    dt.evaluate("document.querySelector('#viewer-0 .v-canvas').scrollIntoView()")
    box = dt.evaluate("(() => { const r = document.querySelector('#viewer-0 .v-canvas').getBoundingClientRect();"
                      " return [r.left + r.width / 3, r.top + r.height / 3]; })()")
    unzoomed = dt.evaluate(CANVAS_SUM)
    dt.call("Input.dispatchMouseEvent", type="mouseWheel", x=box[0], y=box[1], deltaX=0, deltaY=-240)
    dt.wait_for(f"({CANVAS_SUM}) !== {unzoomed}")
    zoomed = dt.evaluate(CANVAS_SUM)
    assert dt.evaluate(SIDE_SUM) != mask_before  # the sample pattern follows the zoom
    # Dragging pans.
    dt.call("Input.dispatchMouseEvent", type="mousePressed", x=box[0], y=box[1], button="left", clickCount=1)
    dt.call("Input.dispatchMouseEvent", type="mouseMoved", x=box[0] + 60, y=box[1] + 40, button="left")
    dt.call("Input.dispatchMouseEvent", type="mouseReleased", x=box[0] + 60, y=box[1] + 40, button="left",
            clickCount=1)
    dt.wait_for(f"({CANVAS_SUM}) !== {zoomed}")
    assert dt.errors() == []


@pytest.mark.slow
def test_leaderboard_checkpoint_select_in_chromium(run, browser):
    dt = browser
    _open(dt, run.report)
    visible = "[...document.querySelectorAll('#leaderboard .lb')].filter((b) => !b.hidden).map((b) => b.dataset.cp)"
    assert dt.evaluate(visible) == ["6"]
    dt.evaluate("""(() => { const s = document.querySelector('#leaderboard .lb-cp'); s.value = '10';
                  s.dispatchEvent(new Event('change')); })()""")
    assert dt.evaluate(visible) == ["10"]
    assert dt.errors() == []


@pytest.mark.slow
def test_page_follows_the_location_hash(run, browser):
    dt = browser
    _open(dt, run.report, "#scene=second&sampler=stratified&cp=10&mode=flip&flip=1")
    second = dt.evaluate("Object.assign({}, document.getElementById('viewer-1').dataset)")
    assert (second["shownSampler"], second["shownCp"], second["shownMode"], second["shownFlipped"]) == (
        "stratified", "10", "flip", "true")
    assert dt.evaluate(SHOWN)["shownSampler"] == "dcm"  # the other scene keeps its default
    assert dt.errors() == []


@pytest.mark.slow
def test_error_detection_is_real(run, browser, tmp_path):
    # A page with a broken script must be caught by the same checks.
    bad = tmp_path / "bad.html"
    bad.write_text(run.report.read_text().replace("const DATA = JSON.parse", "const DATA = JSON.parze"))
    dt = browser
    dt.call("Page.navigate", url=bad.as_uri())
    dt.wait_for("document.readyState === 'complete'")
    assert any("JSON.parze" in str(e) for e in dt.errors())

"""Screenshot a run's HTML report in headless Chromium, for the README.

Usage::

    python -m studies.report_screenshot RUN_DIR [-o report.png] [--state "sampler=dcm&cp=6"]
        [--size 1400,1000] [--chromium /usr/bin/chromium]

Writes ``RUN_DIR/report.html`` first if it is missing. ``--state`` is the
page's location hash (``scene``, ``sampler``, ``cp``, ``mode=wipe|flip``,
``flip=1``), so the screenshot shows a chosen comparison. Prints the output
path, its size and how long the browser took.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.show.report import write_report
from bench.store.layout import RunLayout

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync")


def screenshot(page, output, *, state="", size=(1400, 1000), chromium="/usr/bin/chromium", timeout=120):
    """Render ``page`` (an HTML file) at ``size`` (width, height) into the PNG ``output``.

    Returns
    -------
    seconds : float
        Browser wall time.
    """
    page, output = Path(page).resolve(), Path(output).resolve()
    if not page.is_file():
        raise ValueError(f"page: {str(page)!r} does not exist")
    if not Path(chromium).exists():
        raise ValueError(f"chromium: {chromium!r} is not installed")
    output.parent.mkdir(parents=True, exist_ok=True)
    profile = tempfile.mkdtemp(prefix="dcm-report-shot-")
    url = page.as_uri() + (f"#{state.lstrip('#')}" if state else "")
    t0 = time.perf_counter()
    try:
        # A short virtual-time budget lets the page decode its inlined images before the capture.
        proc = subprocess.run([chromium, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={output}",
                               f"--window-size={size[0]},{size[1]}", "--hide-scrollbars",
                               "--virtual-time-budget=3000", url],
                              capture_output=True, text=True, timeout=timeout)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    if proc.returncode != 0 or not output.is_file():
        raise RuntimeError(f"chromium failed (exit {proc.returncode}): {proc.stderr.strip()[-500:]}")
    return time.perf_counter() - t0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("-o", "--output", type=Path, default=Path("report.png"))
    ap.add_argument("--state", default="", help="location hash, e.g. 'sampler=dcm&cp=6'")
    ap.add_argument("--size", default="1400,1000", help="window WIDTH,HEIGHT")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    args = ap.parse_args(argv)
    try:
        size = tuple(int(v) for v in args.size.split(","))
        if len(size) != 2 or min(size) <= 0:
            raise ValueError
    except ValueError:
        ap.error(f"--size: expected WIDTH,HEIGHT, got {args.size!r}")
    page = RunLayout(args.run_dir).report
    if not page.is_file():
        page = write_report(args.run_dir)
    seconds = screenshot(page, args.output, state=args.state, size=size, chromium=args.chromium)
    print(f"{args.output}: {args.output.stat().st_size} bytes, chromium {seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Screenshot a comparison report (report.html) in headless Chromium: docs/report.png is made this way.

    .venv/bin/python docs/report_screenshot.py out/demo/report/report.html [--out docs/report.png] [--width 1280]

Chromium draws the page as a browser shows it (the report is one self-contained
file, so nothing is fetched), into a window taller than any report; the white
space below the page's end is cut off.  Chromium is found on PATH (chromium,
chromium-browser, google-chrome) or at $CHROMIUM; `apt-get install chromium`
gives it on Debian.  Exits 2 with one line when there is none.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

TALL_PX = 12000  # taller than the demo's report (~6,000 px at 1280 wide); the blank rest is cropped


def find_chromium() -> str | None:
    if os.environ.get("CHROMIUM"):
        return os.environ["CHROMIUM"]
    return next((p for n in ("chromium", "chromium-browser", "google-chrome") if (p := shutil.which(n))), None)


def screenshot(html: Path, out: Path, width: int = 1280, chromium: str | None = None) -> tuple[int, int]:
    """Write ``out`` (PNG) of ``html`` as Chromium draws it at ``width`` px; returns (width, height) after cropping."""
    exe = chromium or find_chromium()
    if exe is None:
        raise FileNotFoundError("no Chromium found (PATH: chromium, chromium-browser, google-chrome; or $CHROMIUM)")
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / "page.png"
        cmd = [exe, "--headless", "--disable-gpu", "--hide-scrollbars", "--no-first-run", f"--user-data-dir={tmp}",
               f"--window-size={width},{TALL_PX}", f"--screenshot={raw}", html.resolve().as_uri()]  # fmt: skip
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.insert(1, "--no-sandbox")  # Chromium refuses to run as root with its sandbox
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        img = cv2.imread(str(raw)) if raw.exists() else None
        if img is None:
            tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"Chromium wrote no screenshot (exit {done.returncode}): {tail}")
    # Crop the window's blank rest: the last row that is not the page's white background, plus a margin.
    ink = np.flatnonzero((img < 250).any(axis=(1, 2)))
    bottom = min(img.shape[0], int(ink[-1]) + 24) if ink.size else img.shape[0]
    cv2.imwrite(str(out), img[:bottom])
    return img.shape[1], bottom


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report", type=Path, help="a report.html written by uavdepth compare or uavdepth demo")
    ap.add_argument("--out", type=Path, default=Path("docs/report.png"))
    ap.add_argument("--width", type=int, default=1280, help="browser window width in px")
    args = ap.parse_args()
    if not args.report.is_file():
        print(f"{args.report}: no such report", file=sys.stderr)
        return 2
    try:
        w, h = screenshot(args.report, args.out, args.width)
    except (FileNotFoundError, RuntimeError, subprocess.TimeoutExpired) as exc:
        print(f"report_screenshot: {exc}", file=sys.stderr)
        return 2
    print(f"{args.out}: {w} x {h} px")
    return 0


if __name__ == "__main__":
    sys.exit(main())

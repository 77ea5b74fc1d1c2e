"""Screenshot a run's ``.rrd`` as a user sees it, and check that every plot panel drew curves.

    python -m medusa_sim.tools.screenshot RUN.rrd OUT.png [--wait 40] [--size 1600x1000]

Rerun's own web viewer (the rerun-sdk's ``rerun --web-viewer``) serves the file on 127.0.0.1;
Debian's headless Chromium opens it and is driven through its DevTools port (``websockets``,
which rerun-sdk installs) to take the screenshot once the viewer has loaded and drawn. Every
helper process is ended when the screenshot is taken or on failure.

:func:`panel_ink` then reads the picture: the plots' grid fills the right
``GRID_SHARE`` of the window below the viewer's top bar, ``GRID_COLUMNS`` wide; in each panel,
below its title bar, the fraction of pixel columns holding a saturated colour (the series are
drawn in the vehicles' colours; the grid, axes, text and time cursor are grey). A curve over the
run covers most columns; a blank panel covers none, and a legend's dots a few percent.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

import numpy as np

from medusa_sim.output.rerun_log import GRID_COLUMNS

#: Time between two pictures while waiting for the viewer to draw [s].
POLL_S = 2.0
#: The plots' share of the window's width (the blueprint's column shares 2 : 3).
GRID_SHARE = 3.0 / 5.0
#: The viewer's top bar and bottom time panel, and a panel's title bar [px at 1000 px high].
TOP_PX, BOTTOM_PX, TITLE_PX = 40, 40, 30


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.25)
    raise RuntimeError(f"screenshot: {what} did not come up within {timeout_s:.0f} s")


async def _capture(cdp_port: int, url: str, wait_s: float, width: int, height: int,
                   until: Callable[[bytes], bool] | None = None) -> bytes:
    import websockets

    tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{cdp_port}/json"))
    page = next(t for t in tabs if t["type"] == "page")
    async with websockets.connect(page["webSocketDebuggerUrl"], max_size=2**28, ping_interval=None) as ws:
        counter = 0

        async def call(method: str, **params):
            nonlocal counter
            counter += 1
            await ws.send(json.dumps({"id": counter, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == counter:
                    return msg

        await call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        await call("Page.navigate", url=url)
        if until is None:
            await asyncio.sleep(wait_s)  # the wasm viewer loads and draws in real time
            shot = await call("Page.captureScreenshot", format="png")
            return base64.b64decode(shot["result"]["data"])
        end = time.monotonic() + wait_s  # a deadline only: the picture is taken once it is ready
        while True:
            await asyncio.sleep(POLL_S)
            png = base64.b64decode((await call("Page.captureScreenshot", format="png"))["result"]["data"])
            if until(png) or time.monotonic() > end:
                return png


def _end(procs: list[subprocess.Popen]) -> None:
    """End each helper and its whole process group (each was started in its own session: the
    viewer and Chromium leave children behind a plain terminate)."""
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def screenshot(rrd: str | Path, out: str | Path, wait_s: float = 40.0, size: tuple[int, int] = (1600, 1000),
               until: Callable[[bytes], bool] | None = None) -> Path:
    """Serve ``rrd`` with Rerun's web viewer, open it in headless Chromium, save a PNG.

    Args:
        rrd: the log.
        out: the PNG to write.
        wait_s: how long the viewer is given to load and draw [s]; with ``until``, the most
            it is given (a deadline, however loaded the machine: the picture is taken as soon
            as ``until`` holds).
        size: the window (width, height) [px].
        until: a test of a picture (PNG bytes) that says the viewer has drawn what is awaited;
            pictures are taken every ``POLL_S`` until it holds.

    Raises:
        RuntimeError: Chromium or the viewer is missing or does not start.
    """
    chromium = shutil.which("chromium")
    rerun_bin = Path(sys.executable).with_name("rerun")
    if chromium is None:
        raise RuntimeError("screenshot: chromium is not installed (apt-get install -y chromium)")
    if not rerun_bin.exists():
        raise RuntimeError(f"screenshot: no Rerun viewer at {rerun_bin}")
    grpc, web, cdp = _free_port(), _free_port(), _free_port()
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "rerun.log"
        procs = []
        try:
            with log.open("w") as fh:
                procs.append(subprocess.Popen([str(rerun_bin), "--web-viewer", "--bind", "127.0.0.1", "--port",
                                               str(grpc), "--web-viewer-port", str(web), str(Path(rrd).resolve())],
                                              stdout=fh, stderr=subprocess.STDOUT, start_new_session=True))
            procs.append(subprocess.Popen(
                [chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                 "--enable-unsafe-swiftshader", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--remote-debugging-address=127.0.0.1",
                 f"--remote-debugging-port={cdp}", f"--user-data-dir={tmp}/profile",
                 f"--window-size={size[0]},{size[1]}", "about:blank"],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
            _wait_for(lambda: "Hosting a web-viewer" in log.read_text(), 60, "Rerun's web viewer")

            def devtools_up() -> bool:
                try:
                    urllib.request.urlopen(f"http://127.0.0.1:{cdp}/json", timeout=1)
                    return True
                except OSError:
                    return False

            _wait_for(devtools_up, 60, "Chromium's DevTools port")
            url = f"http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy"
            png = asyncio.run(_capture(cdp, url, wait_s, *size, until=until))
        finally:
            _end(procs)
    out = Path(out)
    out.write_bytes(png)
    return out


def panel_ink(png: str | Path | bytes, n_panels: int, columns: int = GRID_COLUMNS) -> list[float]:
    """Per plot panel (row by row), the fraction of its pixel columns holding a saturated colour
    (module docstring); ``png`` a file or its bytes."""
    import io

    from PIL import Image

    im = np.asarray(Image.open(io.BytesIO(png) if isinstance(png, bytes) else png).convert("RGB")).astype(float) / 255.0
    hi, lo = im.max(axis=2), im.min(axis=2)
    vivid = ((hi - lo) / np.maximum(hi, 1e-6) > 0.45) & (hi > 0.35)
    h, w = vivid.shape
    scale = h / 1000.0
    top, bottom, title = (int(round(v * scale)) for v in (TOP_PX, BOTTOM_PX, TITLE_PX))
    x0 = int(round(w * (1.0 - GRID_SHARE)))
    rows = math.ceil(n_panels / columns)
    cell_w, cell_h = (w - x0) / columns, (h - top - bottom) / rows
    out = []
    for k in range(n_panels):
        r, c = divmod(k, columns)
        ya, yb = int(top + r * cell_h + title), int(top + (r + 1) * cell_h - 5)
        xa, xb = int(x0 + c * cell_w + 5), int(x0 + (c + 1) * cell_w - 5)
        out.append(float(vivid[ya:yb, xa:xb].any(axis=0).mean()))
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line (module docstring)."""
    p = argparse.ArgumentParser(prog="python -m medusa_sim.tools.screenshot")
    p.add_argument("rrd")
    p.add_argument("out")
    p.add_argument("--wait", type=float, default=40.0, help="seconds for the viewer to load and draw")
    p.add_argument("--size", default="1600x1000", help="window WIDTHxHEIGHT")
    args = p.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    print(f"wrote {screenshot(args.rrd, args.out, args.wait, (width, height))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

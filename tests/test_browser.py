"""End to end in a real browser: serve a map's recording on loopback, open rerun's web viewer
in headless Chromium, and check from screenshots that the 3-D view drew the trajectory.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: fds 3
and 4, NUL-separated JSON), so no debugging port is opened and nothing but the standard
library is needed. The viewer loads slowly under software rendering, so the test polls
screenshots in real time. Skips where Chromium is absent. Set ``TOPOMAP_SCREENSHOT=path.png``
to keep the last screenshot (that is how ``docs/viewer.png`` is made).
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

os.environ.setdefault("RERUN_TELEMETRY", "false")

from childproc import rerun_home_without_analytics

from topomap.viz.colors import palette
from topomap.viz.demo import demo_map
from topomap.viz.tracks import LocalizationTrack

# rerun-sdk is a dependency on Python >= 3.11 only (pyproject.toml): only there may it be absent
if sys.version_info < (3, 11):
    pytest.skip("rerun-sdk needs Python >= 3.11", allow_module_level=True)
import topomap.viz.rerun as viz

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed")

#: Flags that work on this machine: no GPU, no sandbox (root), and no network beyond loopback.
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--mute-audio",
    "--hide-scrollbars",
]
WIDTH, HEIGHT = 1280, 800
#: Real seconds to wait for the viewer to draw (it took ~20 s on 2 shared cores).
RENDER_TIMEOUT = 75.0


class Chromium:
    """Headless Chromium with a DevTools session on a pipe; ``close`` ends its process group."""

    def __init__(self, user_data_dir: Path) -> None:
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def child_fds() -> None:
            # DevTools reads commands on fd 3 and writes replies on fd 4; copy the pipe ends
            # above 10 first so neither dup2 can clobber the other
            a = fcntl.fcntl(to_child_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(from_child_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [
                CHROMIUM,
                *FLAGS,
                f"--user-data-dir={user_data_dir}",
                f"--window-size={WIDTH},{HEIGHT}",
                "--remote-debugging-pipe",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            preexec_fn=child_fds,
            pass_fds=(3, 4),
            start_new_session=True,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0
        self.session: str | None = None

    def call(self, method: str, params: dict | None = None, timeout: float = 30.0) -> dict:
        self._id += 1
        msg: dict = {"id": self._id, "method": method, "params": params or {}}
        if self.session is not None:
            msg["sessionId"] = self.session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while True:
            while b"\0" not in self._buf:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no DevTools reply to {method} in {timeout:.0f} s")
                self._buf += self._read(deadline)
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:  # events and other replies are skipped
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]

    def _read(self, deadline: float) -> bytes:
        import select

        ready, _, _ = select.select(
            [self._from_child], [], [], max(0.0, deadline - time.monotonic())
        )
        if not ready:
            return b""
        chunk = os.read(self._from_child, 1 << 20)
        if not chunk:
            raise RuntimeError("chromium closed the DevTools pipe (crashed?)")
        return chunk

    def open(self, url: str) -> None:
        pages = [t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page"]
        attach = {"targetId": pages[0]["targetId"], "flatten": True}
        self.session = self.call("Target.attachToTarget", attach)["sessionId"]
        metrics = {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False}
        self.call("Emulation.setDeviceMetricsOverride", metrics)
        self.call("Page.navigate", {"url": url})

    def screenshot(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB of the page as it is now."""
        data = base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        return bgr[..., ::-1]

    def close(self) -> None:
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait(timeout=10)


def region_pixels(rgb: np.ndarray, colours: np.ndarray, tol: int = 40) -> list[int]:
    """How many pixels of the 3-D view are close to each region colour."""
    h, w = rgb.shape[:2]
    # the default blueprint puts the 3-D map in the left 3/5, under the top bar, above the tabs
    view = rgb[int(0.08 * h) : int(0.70 * h), : int(0.58 * w)].reshape(-1, 3).astype(np.int32)
    return [int((np.abs(view - c).sum(axis=1) < tol).sum()) for c in colours.astype(np.int32)]


def test_rendered_check_rejects_blank_and_loading_pages() -> None:
    colours = palette(4)
    loading = np.full((HEIGHT, WIDTH, 3), 12, np.uint8)
    assert max(region_pixels(loading, colours)) == 0
    white = np.full((HEIGHT, WIDTH, 3), 250, np.uint8)
    assert max(region_pixels(white, colours)) == 0


@needs_chromium
def test_web_viewer_renders_the_map(tmp_path: Path) -> None:
    topo = demo_map(200)
    q = 40
    track = LocalizationTrack(
        names=tuple(f"q{k}" for k in range(q)),
        predicted=topo.regions[:: 200 // q][:q],
        confidence=np.linspace(0.3, 0.9, q),
        true=topo.regions[:: 200 // q][:q],
    )
    rrd = viz.save_rrd(topo, tmp_path / "map.rrd", localization=track)
    env = rerun_home_without_analytics(tmp_path)  # analytics off, in a temp home
    colours = palette(topo.n_regions)
    t0 = time.monotonic()
    timings: dict[str, float] = {}
    with viz.serve_rrd(rrd, env=env) as server:
        server.wait_ready(timeout=30)
        timings["server"] = time.monotonic() - t0
        browser = Chromium(Path(tempfile.mkdtemp(dir=tmp_path, prefix="chromium-")))
        try:
            browser.open(server.url)
            timings["page"] = time.monotonic() - t0
            counts: list[int] = []
            while time.monotonic() - t0 < RENDER_TIMEOUT:
                time.sleep(2.0)
                shot = browser.screenshot()
                counts = region_pixels(shot, colours)
                if min(counts) > 40:
                    break
            timings["rendered"] = time.monotonic() - t0
        finally:
            browser.close()
        assert server.process.poll() is None, "the rerun server died while serving"
    assert server.process.poll() is not None, "the rerun server outlived its context"
    keep = os.environ.get("TOPOMAP_SCREENSHOT")
    if keep:
        cv2.imwrite(keep, shot[..., ::-1])
    print(f"viewer timings (s): {timings}, region pixels: {counts}")
    # every region's colour is drawn in the 3-D view: the trajectory rendered, not a blank page
    assert min(counts) > 40, f"3-D view not rendered after {RENDER_TIMEOUT:.0f} s: {counts}"
    view = shot[int(0.08 * HEIGHT) : int(0.70 * HEIGHT), : int(0.58 * WIDTH)]
    assert view.std() > 10

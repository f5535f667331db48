"""Load a page in headless Chromium through the DevTools protocol (over a pipe: no port, no
websocket library), collect its console errors and network requests, and take screenshots.

Used by the report tests; Debian's ``chromium`` package provides the browser (the Makefile's
set-up installs it when missing). :func:`chromium_path` is None without it.
"""

from __future__ import annotations

import base64
import fcntl
import io
import json
import os
import queue
import shutil
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["chromium_path", "PageCheck", "load_page"]

# Software WebGL (SwiftShader) so plotly's 3D views draw on a machine without a GPU.
FLAGS = ("--headless", "--disable-gpu", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
         "--disable-sync", "--disable-component-update", "--mute-audio", "--hide-scrollbars")


def chromium_path() -> str | None:
    """The Chromium executable (Debian's ``chromium``), or None."""
    for name in ("chromium", "chromium-browser"):
        p = shutil.which(name)
        if p:
            return p
    return None


@dataclass
class PageCheck:
    """What :func:`load_page` saw.

    Attributes:
        screenshot: (H, W, 3) uint8 of the viewport.
        clips: (h, w, 3) uint8 screenshots of the elements matched by ``clip_selector``.
        errors: console errors, uncaught exceptions, error log entries and failed loads.
        warnings: console warnings.
        requests: URLs the page asked for.
        plots_ready: every plotly view had drawn its WebGL canvas before the screenshot.
    """

    screenshot: np.ndarray
    clips: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    requests: list = field(default_factory=list)
    plots_ready: bool = False


class _Pipe:
    def __init__(self, exe: str, profile: str):
        cmd_r, self.cmd_w = os.pipe()
        self.out_r, out_w = os.pipe()
        # Chromium reads commands from fd 3 and writes replies to fd 4: move our ends above 9 first
        # so that placing them at 3 and 4 in the child cannot clobber one with the other.
        hi_r, hi_w = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10), fcntl.fcntl(out_w, fcntl.F_DUPFD, 10)
        os.close(cmd_r)
        os.close(out_w)

        def place() -> None:
            os.dup2(hi_r, 3)
            os.dup2(hi_w, 4)

        args = [exe, *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-pipe"]
        self.proc = subprocess.Popen(args, pass_fds=(3, 4, hi_r, hi_w), preexec_fn=place, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        os.close(hi_r)
        os.close(hi_w)
        self.events: queue.Queue = queue.Queue()
        self.replies: dict = {}
        self.cv = threading.Condition()
        self.next_id = 0
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self.out_r, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                with self.cv:
                    self.replies[None] = "closed"
                    self.cv.notify_all()
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                msg = json.loads(raw)
                if "id" in msg:
                    with self.cv:
                        self.replies[msg["id"]] = msg
                        self.cv.notify_all()
                else:
                    self.events.put(msg)

    def call(self, method: str, params: dict | None = None, session: str | None = None, timeout: float = 30.0) -> dict:
        self.next_id += 1
        i = self.next_id
        msg = {"id": i, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.cmd_w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        with self.cv:
            while i not in self.replies:
                if None in self.replies:
                    raise RuntimeError(f"chromium exited while waiting for {method}")
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"chromium did not answer {method} in {timeout} s")
                self.cv.wait(left)
            r = self.replies.pop(i)
        if "error" in r:
            raise RuntimeError(f"{method}: {r['error']}")
        return r.get("result", {})

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5)
        except Exception:  # noqa: BLE001 - it is going away either way
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self.cmd_w, self.out_r):
            try:
                os.close(fd)
            except OSError:
                pass


def _png(b64: str) -> np.ndarray:
    from PIL import Image

    with Image.open(io.BytesIO(base64.b64decode(b64))) as im:
        return np.asarray(im.convert("RGB"))


def _describe_console(p: dict) -> str:
    parts = []
    for a in p.get("args", []):
        parts.append(str(a.get("value", a.get("description", a.get("type")))))
    return " ".join(parts)


def load_page(path: str | Path, size: tuple[int, int] = (1200, 900), clip_selector: str | None = None,
              settle_s: float = 0.5, timeout: float = 60.0) -> PageCheck:
    """Open ``path`` (a local HTML file) in headless Chromium and report what happened.

    Waits for the load event and for every plotly 3D view (``.js-plotly-plot``) to hold its WebGL
    canvas, then ``settle_s`` more, then takes a viewport screenshot of ``size`` (W, H) and one of
    each element matching ``clip_selector`` (scrolled into view).

    Raises:
        RuntimeError: no Chromium on this machine, or it failed.
    """
    import tempfile

    exe = chromium_path()
    if exe is None:
        raise RuntimeError("chromium is not installed (apt-get install -y chromium)")
    url = Path(path).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="hoikit-chromium-") as profile:
        cdp = _Pipe(exe, profile)
        try:
            target = cdp.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            s = cdp.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for m in ("Runtime.enable", "Log.enable", "Page.enable", "Network.enable"):
                cdp.call(m, session=s)
            W, H = size
            cdp.call("Emulation.setDeviceMetricsOverride", {"width": W, "height": H, "deviceScaleFactor": 1,
                                                             "mobile": False}, session=s)
            cdp.call("Page.navigate", {"url": url}, session=s)
            out = PageCheck(screenshot=np.zeros((0, 0, 3), np.uint8))
            end = time.monotonic() + timeout
            loaded = False

            def drain(block: float) -> None:
                nonlocal loaded
                try:
                    ev = cdp.events.get(timeout=block)
                except queue.Empty:
                    return
                m, p = ev.get("method"), ev.get("params", {})
                if m == "Page.loadEventFired":
                    loaded = True
                elif m == "Runtime.consoleAPICalled":
                    text = f"console.{p.get('type')}: {_describe_console(p)}"
                    if p.get("type") in ("error", "assert"):
                        out.errors.append(text)
                    elif p.get("type") == "warning":
                        out.warnings.append(text)
                elif m == "Runtime.exceptionThrown":
                    d = p.get("exceptionDetails", {})
                    out.errors.append(f"uncaught: {d.get('exception', {}).get('description') or d.get('text')}")
                elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                    e = p["entry"]
                    out.errors.append(f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}".strip())
                elif m == "Network.requestWillBeSent":
                    out.requests.append(p.get("request", {}).get("url", ""))
                elif m == "Network.loadingFailed" and not p.get("canceled"):
                    out.errors.append(f"failed load: {p.get('errorText')}")

            while not loaded and time.monotonic() < end:
                drain(0.2)
            if not loaded:
                raise TimeoutError(f"{url} did not finish loading in {timeout} s")
            ready_js = ("(() => { const d = [...document.querySelectorAll('.js-plotly-plot')];"
                        " return d.every(x => x.querySelector('.gl-container canvas, canvas')); })()")
            while time.monotonic() < end:
                r = cdp.call("Runtime.evaluate", {"expression": ready_js, "returnByValue": True}, session=s)
                if r.get("result", {}).get("value"):
                    out.plots_ready = True
                    break
                drain(0.2)
            t_settle = time.monotonic() + settle_s
            while time.monotonic() < t_settle:
                drain(0.05)
            out.screenshot = _png(cdp.call("Page.captureScreenshot", {"format": "png"}, session=s)["data"])
            if clip_selector:
                js = (f"[...document.querySelectorAll({json.dumps(clip_selector)})].map(e => {{"
                      " e.scrollIntoView(); const r = e.getBoundingClientRect();"
                      " return [r.x + window.scrollX, r.y + window.scrollY, r.width, r.height]; })")
                rects = cdp.call("Runtime.evaluate", {"expression": js, "returnByValue": True}, session=s)
                for x, y, w, h in rects.get("result", {}).get("value") or []:
                    if w < 1 or h < 1:
                        continue
                    clip = {"x": x, "y": y, "width": w, "height": h, "scale": 1}
                    shot = cdp.call("Page.captureScreenshot", {"format": "png", "clip": clip,
                                                               "captureBeyondViewport": True}, session=s)
                    out.clips.append(_png(shot["data"]))
            while True:  # late messages
                before = (len(out.errors), len(out.requests))
                drain(0.1)
                if (len(out.errors), len(out.requests)) == before and cdp.events.empty():
                    break
            return out
        finally:
            cdp.close()

"""A headless Chromium for the tests: open a page, collect its console errors, broken images and
sections, keep a full-page screenshot.

Import as ``from browser import Browser`` (``tests/conftest.py`` puts this folder on
``sys.path``).  The browser is Debian's ``chromium`` (``.ci/run`` installs it), driven through the
DevTools protocol over a pipe (``--remote-debugging-pipe``: JSON messages ending in a NUL byte on
file descriptors 3 and 4), so no driver library and no network port is needed.  One
:class:`Browser` is one browser process; each :meth:`Browser.open` loads a page in a fresh tab.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Browser", "PageLoad", "chromium"]

#: What the page tells about itself once loaded: every image (loaded or not, its size), the
#: sections' ids and headings, the links' targets, the body's size.
_PROBE = """(() => ({
  images: Array.from(document.images).map(i => ({alt: i.alt, complete: i.complete,
    width: i.naturalWidth, height: i.naturalHeight, src: i.src.slice(0, 40)})),
  sections: Array.from(document.querySelectorAll('section')).map(s => {
    const h = s.querySelector('h2'), heading = h ? h.textContent : '';
    return {id: s.id, heading: heading, body: s.innerText.length - heading.length,
            shown: s.getBoundingClientRect().height > 0};
  }),
  links: Array.from(document.links).map(a => a.getAttribute('href')),
  title: document.title,
  width: document.documentElement.scrollWidth, height: document.documentElement.scrollHeight,
}))()"""


def chromium() -> str | None:
    """The Chromium executable (``FLEXDESIGN_CHROMIUM``, else ``chromium`` on the path)."""
    return os.environ.get("FLEXDESIGN_CHROMIUM") or shutil.which("chromium")


@dataclass
class PageLoad:
    """What loading one page gave: its console errors (console.error, uncaught exceptions, the
    browser's own error log: a resource that failed to load, a blocked request), its images
    (``alt``, ``complete``, natural ``width``/``height``), its sections (``id``, ``heading``,
    ``body``: the length of the text under the heading, ``shown``: laid out with a height),
    its links and the screenshot's path."""

    url: str
    errors: list[str] = field(default_factory=list)
    images: list[dict] = field(default_factory=list)
    sections: list[dict] = field(default_factory=list)
    links: list[str] = field(default_factory=list)
    title: str = ""
    screenshot: Path | None = None

    @property
    def broken_images(self) -> list[dict]:
        """The images that did not load or decode (no natural size)."""
        return [i for i in self.images if not i["complete"] or i["width"] == 0 or i["height"] == 0]


class Browser:
    """One headless Chromium process (a context manager); see the module docstring."""

    def __init__(self, *, width: int = 1280, height: int = 900, timeout_s: float = 60.0) -> None:
        exe = chromium()
        if exe is None:
            raise FileNotFoundError("chromium not found (install Debian's chromium package, or "
                                    "set FLEXDESIGN_CHROMIUM)")
        self.timeout_s = timeout_s
        self._profile = tempfile.TemporaryDirectory(prefix="fd-chromium-")
        to_browser_r, self._to_browser = os.pipe()
        self._from_browser, from_browser_w = os.pipe()
        # high descriptors, so that placing them at 3 and 4 in the child clobbers nothing
        ends = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_browser_r, from_browser_w)]
        for fd in (to_browser_r, from_browser_w):
            os.close(fd)

        def _child() -> None:  # in the child, before exec (Python's descriptors are not inherited)
            os.dup2(ends[0], 3)
            os.dup2(ends[1], 4)

        args = [exe, "--headless", "--remote-debugging-pipe", "--no-first-run",
                "--no-default-browser-check", "--disable-gpu", "--disable-extensions",
                "--disable-background-networking", "--disable-sync", "--mute-audio",
                f"--user-data-dir={self._profile.name}", f"--window-size={width},{height}"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            args.append("--no-sandbox")              # Chromium refuses its sandbox as root
        self._log = open(Path(self._profile.name) / "stderr.log", "w+b")  # noqa: SIM115
        self._proc = subprocess.Popen(args + ["about:blank"], close_fds=False,
                                      preexec_fn=_child, stdin=subprocess.DEVNULL,
                                      stdout=subprocess.DEVNULL, stderr=self._log)
        for fd in ends:
            os.close(fd)
        self._buffer = b""
        self._next_id = 0
        self._events: list[dict] = []
        self._size = (width, height)

    # -- the protocol ----------------------------------------------------------------------------

    def _send(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_browser, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._receive()
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"chromium: {method}: {reply['error']}")
                return reply.get("result", {})
            self._events.append(reply)

    def _receive(self) -> dict:
        deadline = time.monotonic() + self.timeout_s
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._from_browser], [], [], max(left, 0))
            if not ready:
                raise TimeoutError(f"chromium: no answer in {self.timeout_s} s")
            chunk = os.read(self._from_browser, 1 << 20)
            if not chunk:
                self._log.seek(0)
                err = self._log.read().decode(errors="replace")
                raise RuntimeError(f"chromium exited (status {self._proc.poll()}): {err[-2000:]}")
            self._buffer += chunk
        message, _, self._buffer = self._buffer.partition(b"\0")
        return json.loads(message)

    def _wait_for(self, method: str, session: str) -> None:
        for i, ev in enumerate(self._events):
            if ev.get("method") == method and ev.get("sessionId") == session:
                del self._events[i]
                return
        while True:
            ev = self._receive()
            if ev.get("method") == method and ev.get("sessionId") == session:
                return
            self._events.append(ev)

    # -- pages -----------------------------------------------------------------------------------

    def open(self, path: str | Path, *, screenshot: str | Path | None = None,
             window: str | Path | None = None) -> PageLoad:
        """Load the local file ``path`` in a new tab, wait for its load event and probe it;
        with ``screenshot``, write a PNG of the whole page there, with ``window`` one of what the
        window shows (the top of the page)."""
        url = Path(path).resolve().as_uri()
        target = self._send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self._send("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self._send(f"{domain}.enable", session=session)
        self._send("Emulation.setDeviceMetricsOverride",        # the window: exactly this size
                   {"width": self._size[0], "height": self._size[1], "deviceScaleFactor": 1,
                    "mobile": False}, session)
        self._send("Page.navigate", {"url": url}, session)
        self._wait_for("Page.loadEventFired", session)
        probe = self._send("Runtime.evaluate", {"expression": _PROBE, "returnByValue": True},
                           session)["result"]["value"]
        page = PageLoad(url, images=probe["images"], sections=probe["sections"],
                        links=probe["links"], title=probe["title"])
        whole = {"x": 0, "y": 0, "scale": 1, "width": max(probe["width"], self._size[0]),
                 "height": probe["height"]}
        top = {"x": 0, "y": 0, "scale": 1, "width": self._size[0], "height": self._size[1]}
        for out, clip in ((screenshot, whole), (window, top)):
            if out is None:
                continue
            data = self._send("Page.captureScreenshot", {"format": "png", "clip": clip,
                                                          "captureBeyondViewport": clip is whole},
                              session)["data"]
            Path(out).parent.mkdir(parents=True, exist_ok=True)
            Path(out).write_bytes(base64.b64decode(data))
        page.screenshot = None if screenshot is None else Path(screenshot)
        page.errors = self._errors(session)
        self._send("Target.closeTarget", {"targetId": target})
        return page

    def _errors(self, session: str) -> list[str]:
        out, rest = [], []
        for ev in self._events:
            if ev.get("sessionId") != session:
                if ev.get("sessionId"):
                    rest.append(ev)          # another tab's (none is open at once here)
                continue
            method, params = ev.get("method"), ev.get("params", {})
            if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
                out.append("console: " + " ".join(str(a.get("value", a.get("description", "")))
                                                  for a in params.get("args", [])))
            elif method == "Runtime.exceptionThrown":
                details = params.get("exceptionDetails", {})
                out.append("exception: " + str(details.get("exception", {}).get(
                    "description", details.get("text", ""))))
            elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
                entry = params["entry"]
                out.append(f"{entry.get('source')}: {entry.get('text')} {entry.get('url', '')}".strip())
        self._events = rest
        return out

    def close(self) -> None:
        """End the browser process (and remove its profile)."""
        if self._proc.poll() is None:
            try:
                self._send("Browser.close")
            except (RuntimeError, TimeoutError, OSError):
                pass
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        for fd in (self._to_browser, self._from_browser):
            try:
                os.close(fd)
            except OSError:
                pass
        self._log.close()
        self._profile.cleanup()

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

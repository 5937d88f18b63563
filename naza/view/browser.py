"""Headless Chromium driven over the Chrome DevTools protocol, for screenshots and the view's tests.

The browser is the system's (Debian's ``chromium`` package); the protocol runs over a pipe
(``--remote-debugging-pipe``: JSON messages ending in a NUL byte on file descriptors 3 and 4),
so no port is opened and no client library is needed. One page, one session::

    with Browser() as b:
        page = b.new_page(1280, 800)
        page.goto("http://127.0.0.1:8765/")
        page.wait_for("window.nazaView && window.nazaView.ready", 20.0)
        page.requested()               # every address it loaded
        png = page.screenshot()
        page.console_errors()          # console.error calls, exceptions, failed loads

WebGL runs on SwiftShader (software) in headless mode.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import queue
import shutil
import subprocess
import tempfile
import threading
import time
from typing import Any

CHROMIUM_CANDIDATES: tuple[str, ...] = ("chromium", "chromium-browser", "google-chrome")
"""Executables tried, in order, on PATH (``NAZA_CHROMIUM`` names one explicitly)."""
CHROMIUM_FLAGS: tuple[str, ...] = (
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-quic", "--no-first-run", "--no-default-browser-check", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--disable-extensions", "--mute-audio",
    "--hide-scrollbars", "--remote-debugging-pipe",
)
"""Launch flags: headless, software WebGL, nothing that reaches the network on its own."""


class BrowserError(RuntimeError):
    """The browser is missing, did not start, or a protocol call failed."""


def find_chromium() -> str | None:
    """Path of a Chromium executable (``NAZA_CHROMIUM`` first), or None."""
    env = os.environ.get("NAZA_CHROMIUM")
    if env:
        return env if os.path.isfile(env) and os.access(env, os.X_OK) else None
    for name in CHROMIUM_CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class Browser:
    """A headless Chromium process with a fresh profile, stopped on :meth:`close`.

    Args:
        executable: the browser (default: :func:`find_chromium`).

    Raises:
        BrowserError: no browser found, or it did not answer.
    """

    def __init__(self, executable: str | None = None) -> None:
        exe = executable or find_chromium()
        if exe is None:
            raise BrowserError("no Chromium found (apt-get install chromium, or set NAZA_CHROMIUM to its path)")
        self._profile = tempfile.mkdtemp(prefix="naza-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def fds() -> None:   # the child reads commands on fd 3 and answers on fd 4 (our own fds are CLOEXEC)
            high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (to_child_r, from_child_w)]   # clear of 3 and 4
            os.dup2(high[0], 3)
            os.dup2(high[1], 4)

        self.proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}", "about:blank"],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, preexec_fn=fds, close_fds=False)
        os.close(to_child_r)
        os.close(from_child_w)
        self._next_id = 0
        self._lock = threading.Lock()
        self._replies: dict[int, queue.Queue[dict[str, Any]]] = {}
        self._events: dict[str, queue.Queue[dict[str, Any]]] = {}
        self._reader = threading.Thread(target=self._read, name="cdp-reader", daemon=True)
        self._reader.start()
        try:
            self.version = self.call("Browser.getVersion", timeout_s=30.0)
        except BaseException:
            self.close()
            raise

    # -- protocol ---------------------------------------------------------------------
    def _read(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self._from_child, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                break
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                msg = json.loads(raw)
                if "id" in msg:
                    with self._lock:
                        q = self._replies.get(msg["id"])
                    if q is not None:
                        q.put(msg)
                else:
                    self._session_events(msg.get("sessionId", "")).put(msg)
        with self._lock:                  # wake every waiter: the browser is gone
            for q in self._replies.values():
                q.put({"error": {"message": "the browser closed the connection"}})

    def _session_events(self, session: str) -> queue.Queue[dict[str, Any]]:
        with self._lock:
            return self._events.setdefault(session, queue.Queue())

    def call(self, method: str, params: dict[str, Any] | None = None, session: str | None = None,
             timeout_s: float = 30.0) -> dict[str, Any]:
        """Send one command and wait for its result.

        Raises:
            BrowserError: the browser answered an error, or nothing within ``timeout_s``.
        """
        with self._lock:
            self._next_id += 1
            mid = self._next_id
            q: queue.Queue[dict[str, Any]] = queue.Queue()
            self._replies[mid] = q
        msg: dict[str, Any] = {"id": mid, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        try:
            os.write(self._to_child, json.dumps(msg).encode() + b"\0")
            reply = q.get(timeout=timeout_s)
        except queue.Empty:
            raise BrowserError(f"{method}: no answer from the browser within {timeout_s} s") from None
        except OSError as exc:
            raise BrowserError(f"{method}: the browser is gone ({exc})") from None
        finally:
            with self._lock:
                self._replies.pop(mid, None)
        if "error" in reply:
            raise BrowserError(f"{method}: {reply['error'].get('message')}")
        return reply.get("result", {})

    def new_page(self, width: int = 1280, height: int = 800) -> "Page":
        """Open a tab of ``width`` x ``height`` CSS pixels, attached, with console, log and network events on."""
        target = self.call("Target.createTarget", {"url": "about:blank"})
        session = self.call("Target.attachToTarget", {"targetId": target["targetId"], "flatten": True})["sessionId"]
        page = Page(self, session)
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session=session)
        self.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height, "deviceScaleFactor": 1,
                                                         "mobile": False}, session=session)
        return page

    def close(self) -> None:
        """Stop the browser and remove its profile."""
        if self.proc.poll() is None:
            try:
                os.write(self._to_child, json.dumps({"id": 0, "method": "Browser.close"}).encode() + b"\0")
                self.proc.wait(timeout=5.0)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait(timeout=5.0)
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Page:
    """One attached tab: navigate, evaluate, wait, screenshot, and what its console said."""

    def __init__(self, browser: Browser, session: str) -> None:
        self.browser = browser
        self.session = session
        self.console: list[dict[str, Any]] = []
        """Every console message, exception and log entry seen so far ({"level", "text"})."""
        self.requests: list[str] = []
        """The address of every request the page made."""

    def call(self, method: str, params: dict[str, Any] | None = None, timeout_s: float = 30.0) -> dict[str, Any]:
        """A command in this page's session."""
        self._drain()
        return self.browser.call(method, params, self.session, timeout_s)

    def _drain(self) -> None:
        q = self.browser._session_events(self.session)
        while True:
            try:
                ev = q.get_nowait()
            except queue.Empty:
                return
            method, p = ev.get("method"), ev.get("params", {})
            if method == "Runtime.consoleAPICalled":
                text = " ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", []))
                self.console.append({"level": p.get("type"), "text": text})
            elif method == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                self.console.append({"level": "exception",
                                     "text": d.get("exception", {}).get("description", d.get("text", ""))})
            elif method == "Network.requestWillBeSent":
                self.requests.append(p.get("request", {}).get("url", ""))
            elif method == "Log.entryAdded":
                e = p.get("entry", {})
                self.console.append({"level": e.get("level"), "text": f"{e.get('text')} {e.get('url', '')}"})

    def requested(self) -> list[str]:
        """Every address the page requested so far."""
        self._drain()
        return list(self.requests)

    def console_errors(self) -> list[str]:
        """Console errors, uncaught exceptions and failed loads seen so far."""
        self._drain()
        return [m["text"] for m in self.console if m["level"] in ("error", "exception", "assert")]

    def goto(self, url: str, timeout_s: float = 30.0) -> None:
        """Navigate and wait for the load event."""
        self.call("Page.navigate", {"url": url})
        self.wait_for("document.readyState === 'complete'", timeout_s)

    def evaluate(self, expression: str, timeout_s: float = 30.0) -> Any:
        """The JSON value of a JavaScript expression (promises awaited).

        Raises:
            BrowserError: the expression threw.
        """
        r = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True},
                      timeout_s)
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            raise BrowserError(f"{expression[:80]}: {d.get('exception', {}).get('description', d.get('text'))}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout_s: float = 20.0, poll_s: float = 0.05) -> Any:
        """Evaluate ``expression`` until it is truthy; its value.

        Raises:
            BrowserError: still falsy after ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            v = self.evaluate(expression)
            if v:
                return v
            if time.monotonic() > deadline:
                raise BrowserError(f"waited {timeout_s} s for {expression!r}; console: {self.console[-5:]}")
            time.sleep(poll_s)

    def screenshot(self) -> bytes:
        """A PNG of the viewport."""
        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])


def screenshot(url: str, path: str, width: int = 1400, height: int = 820, ready: str = "window.nazaView.ready",
               before: str | None = None, settle: str | None = None, timeout_s: float = 60.0) -> list[str]:
    """Open ``url`` headless, wait for ``ready``, run ``before``, wait for ``settle``, write a PNG; console errors."""
    with Browser() as b:
        page = b.new_page(width, height)
        page.goto(url, timeout_s)
        page.wait_for(ready, timeout_s)
        if before:
            page.evaluate(before)
        if settle:
            page.wait_for(settle, timeout_s)
        time.sleep(0.3)                   # two animation frames at least after the last change
        with open(path, "wb") as fh:
            fh.write(page.screenshot())
        return page.console_errors()

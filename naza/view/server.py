"""The view's web server: the page, its vendored three.js, the scene, frames, and a live stream.

Standard library only (``http.server`` in threads, Server-Sent Events for the live stream), so the
view adds no dependency; the page's script and three.js are files of this package (``static/``),
nothing is loaded from elsewhere. Routes (GET only)::

    /                 the page (static/index.html)
    /static/NAME      the page's files (a fixed list)
    /api/scene        the scene (naza.view.scene.scene_json): geometry, terrain, limits, mode
    /api/series       the plot series: {"columns": [...], "rows": [[...], ...]} (live: and "seq", the newest)
    /api/frame?i=K    replay: frame K (naza.view.scene); live: the latest frame
    /api/stream       live: "frame" events (the newest frame, the series rows since the last event;
                      ?after=SEQ starts from the rows after frame SEQ), "end" when the run ends

The server listens on loopback unless told otherwise (:func:`check_host`).
"""

from __future__ import annotations

import errno
import ipaddress
import json
import math
import os
import socket
import threading
from collections import deque
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any
from urllib.parse import parse_qs, urlsplit

from naza.view.runs import RunRecord
from naza.view.scene import Framer, SceneSpec, scene_json, series_columns

STATIC_DIR = os.path.join(os.path.dirname(__file__), "static")
"""The page's files."""
STATIC_FILES: dict[str, str] = {
    "index.html": "text/html; charset=utf-8",
    "app.js": "text/javascript; charset=utf-8",
    "plots.js": "text/javascript; charset=utf-8",
    "view.css": "text/css; charset=utf-8",
    "three.module.js": "text/javascript; charset=utf-8",
    "three.core.js": "text/javascript; charset=utf-8",
    "OrbitControls.js": "text/javascript; charset=utf-8",
    "LICENSE-three.txt": "text/plain; charset=utf-8",
}
"""Files served under /static/ and their content types (nothing else is served)."""
DEFAULT_PORT = 8765
"""The view's default TCP port."""
DEFAULT_HOST = "127.0.0.1"
"""The view's default address (loopback)."""


class ViewError(ValueError):
    """The view cannot start: a port in use, an address refused (the user's choice to change)."""


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_host(host: str, allow_remote: bool) -> None:
    """Refuse a non-loopback address unless ``allow_remote``.

    Raises:
        ViewError: ``host`` is not loopback and not allowed.
    """
    if not is_loopback(host) and not allow_remote:
        raise ViewError(f"{host} is not a loopback address: the view listens on loopback (127.0.0.1) unless the "
                        f"address is given with --view-host {host} (then anyone who reaches this machine can watch)")


# ------------------------------------------------------------------------------------
# sources: what a server shows
class ReplaySource:
    """A recorded run: its series once, its frames on demand.

    Args:
        spec: the scene.
        record: the run.
        max_series_rows: the plots get at most this many rows (every k-th sample).
    """

    mode = "replay"

    def __init__(self, spec: SceneSpec, record: RunRecord, max_series_rows: int = 6000) -> None:
        if record.n_legs != spec.robot.n_legs:
            raise ValueError(f"{record.run_dir}: the record has {record.n_legs} legs, the robot model "
                             f"{spec.robot.n_legs}")
        self.spec, self.record = spec, record
        self.framer = Framer(spec.robot)
        every = max(1, math.ceil(len(record) / max_series_rows))
        r = record
        self._series = {"columns": series_columns(r.n_legs),
                        "rows": [self.framer.series_row(r.t_s[k], r.body_pose[k], r.body_ref[k], r.thrust_n[k],
                                                        r.stance[k]) for k in range(0, len(r), every)]}
        self._lock = threading.Lock()
        self._cache: dict[int, dict[str, Any]] = {}

    def scene(self) -> dict[str, Any]:
        """The scene with the record's span."""
        r = self.record
        return scene_json(self.spec, self.mode, t_start_s=float(r.t_s[0]), t_end_s=float(r.t_s[-1]),
                          samples=len(r), times_s=[round(float(t), 6) for t in r.t_s],
                          stance_source=r.stance_source, run_dir=r.run_dir)

    def series(self) -> dict[str, Any]:
        """The plot series."""
        return self._series

    def frame(self, i: int | None) -> dict[str, Any]:
        """Frame ``i`` (clipped to the record)."""
        r = self.record
        k = min(max(int(i or 0), 0), len(r) - 1)
        with self._lock:
            hit = self._cache.get(k)
        if hit is not None:
            return hit
        f = self.framer.frame(r.t_s[k], r.body_pose[k], r.body_ref[k], r.foot_act[k], r.foot_ref[k],
                              r.thrust_n[k], r.stance[k], r.mode[k])
        f["i"] = k
        with self._lock:
            if len(self._cache) > 512:
                self._cache.clear()
            self._cache[k] = f
        return f


class LiveSource:
    """A run in progress: the latest frame and a bounded history of series rows.

    Memory stays bounded over any run: ``history_rows`` rows, one frame.

    Args:
        spec: the scene.
        history_rows: series rows kept for a page that connects late (the oldest are dropped).
    """

    mode = "live"

    def __init__(self, spec: SceneSpec, history_rows: int = 20000) -> None:
        self.spec = spec
        self.framer = Framer(spec.robot)
        self._cond = threading.Condition()
        self._rows: deque[tuple[int, list[Any]]] = deque(maxlen=history_rows)
        self._frame: dict[str, Any] | None = None
        self._seq = 0
        self.ended: str | None = None
        """Why the run ended (None while it runs)."""

    def scene(self) -> dict[str, Any]:
        """The scene."""
        return scene_json(self.spec, self.mode)

    def series(self) -> dict[str, Any]:
        """The history of series rows."""
        with self._cond:
            return {"columns": series_columns(self.spec.robot.n_legs), "rows": [r for _, r in self._rows],
                    "seq": self._seq}

    def frame(self, i: int | None = None) -> dict[str, Any] | None:
        """The latest frame (None before the first)."""
        with self._cond:
            return self._frame

    def latest_seq(self) -> int:
        """Number of the newest frame (0 before the first)."""
        with self._cond:
            return self._seq

    def publish(self, frame: dict[str, Any], row: list[Any]) -> None:
        """A new frame and its series row (wakes every stream)."""
        with self._cond:
            self._seq += 1
            frame["seq"] = self._seq
            self._frame = frame
            self._rows.append((self._seq, row))
            self._cond.notify_all()

    def end(self, reason: str) -> None:
        """The run ended: streams send ``end`` and close."""
        with self._cond:
            self.ended = reason
            self._cond.notify_all()

    def wait(self, seq: int, timeout_s: float) -> tuple[int, dict[str, Any] | None, list[list[Any]], str | None]:
        """Wait for a frame newer than ``seq``: (newest seq, frame, the rows after ``seq``, end reason)."""
        with self._cond:
            self._cond.wait_for(lambda: self._seq > seq or self.ended is not None, timeout=timeout_s)
            rows = [r for s, r in self._rows if s > seq]
            return self._seq, (self._frame if self._seq > seq else None), rows, self.ended


# ------------------------------------------------------------------------------------
class _Handler(BaseHTTPRequestHandler):
    server: "ViewServer"
    protocol_version = "HTTP/1.1"

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - the base class's name
        """Quiet: the view prints its address once, not every request."""

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        """Serve one GET."""
        url = urlsplit(self.path)
        path = url.path
        src = self.server.source
        try:
            if path in ("/", "/index.html"):
                self._file("index.html")
            elif path.startswith("/static/"):
                self._file(path[len("/static/"):])
            elif path == "/api/scene":
                self._json(src.scene())
            elif path == "/api/series":
                self._json(src.series())
            elif path == "/api/frame":
                q = parse_qs(url.query).get("i", [None])[0]
                try:
                    i = None if q is None else int(q)
                except ValueError:
                    self._error(HTTPStatus.BAD_REQUEST, f"i must be an integer, got {q!r}")
                    return
                f = src.frame(i)
                if f is None:
                    self._error(HTTPStatus.NOT_FOUND, "no frame yet")
                else:
                    self._json(f)
            elif path == "/api/stream" and isinstance(src, LiveSource):
                after = parse_qs(url.query).get("after", [""])[0]
                self._stream(src, int(after) if after.isdigit() else None)
            else:
                self._error(HTTPStatus.NOT_FOUND, f"no such page: {path}")
        except (BrokenPipeError, ConnectionResetError):
            pass
        except (ValueError, OSError) as exc:     # a record the page cannot be shown: say so, keep serving
            self._error(HTTPStatus.INTERNAL_SERVER_ERROR, f"{path}: {type(exc).__name__}: {exc}")

    def _file(self, name: str) -> None:
        ctype = STATIC_FILES.get(name)
        if ctype is None:
            self._error(HTTPStatus.NOT_FOUND, f"no such file: {name}")
            return
        with open(os.path.join(STATIC_DIR, name), "rb") as fh:
            body = fh.read()
        self._send(HTTPStatus.OK, ctype, body, cache=name.startswith(("three", "Orbit")))

    def _json(self, obj: Any) -> None:
        self._send(HTTPStatus.OK, "application/json", json.dumps(obj, allow_nan=False).encode())

    def _error(self, status: HTTPStatus, text: str) -> None:
        self._send(status, "text/plain; charset=utf-8", text.encode())

    def _send(self, status: HTTPStatus, ctype: str, body: bytes, cache: bool = False) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "max-age=3600" if cache else "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _stream(self, src: LiveSource, after: int | None) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        # from the page's last series row (``after``: the rows it missed since, as far as kept), else from
        # the newest frame
        seq = src.latest_seq()
        seq = max(0, seq - 1) if after is None else min(after, max(0, seq - 1))
        while not self.server.closing:
            seq, frame, rows, ended = src.wait(seq, timeout_s=1.0)
            if frame is not None:
                msg = json.dumps({"frame": frame, "rows": rows}, allow_nan=False)
                self.wfile.write(f"event: frame\ndata: {msg}\n\n".encode())
            elif ended is None:
                self.wfile.write(b": keep-alive\n\n")
            if ended is not None and frame is None:
                self.wfile.write(f"event: end\ndata: {json.dumps(ended)}\n\n".encode())
                self.wfile.flush()
                return
            self.wfile.flush()


class ViewServer(ThreadingHTTPServer):
    """The view's HTTP server, serving one source, in a thread of its own.

    Args:
        source: a :class:`ReplaySource` or a :class:`LiveSource`.
        host: address to listen on (loopback unless ``allow_remote``).
        port: TCP port (0: any free one).
        allow_remote: the caller was told a non-loopback address on purpose.

    Raises:
        ViewError: the address is refused, or the port is in use (naming both).
    """

    daemon_threads = True

    def __init__(self, source: ReplaySource | LiveSource, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT,
                 allow_remote: bool = False) -> None:
        check_host(host, allow_remote)
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise ViewError(f"view port must be in 0..65535, got {port!r}")
        self.source = source
        self.closing = False
        if ":" in host:
            self.address_family = socket.AF_INET6
        try:
            super().__init__((host, port), _Handler)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ViewError(f"port {port} on {host} is in use (another view or server listens there): choose "
                                "another with --view-port PORT (0 picks a free one)") from None
            raise ViewError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
        self._thread = threading.Thread(target=self.serve_forever, name="naza-view", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        """The port it listens on."""
        return int(self.server_address[1])

    @property
    def url(self) -> str:
        """The page's address."""
        host = self.server_address[0]
        return f"http://[{host}]:{self.port}/" if ":" in host else f"http://{host}:{self.port}/"

    def close(self) -> None:
        """Stop serving (streams end within a second) and release the port."""
        self.closing = True
        if isinstance(self.source, LiveSource) and self.source.ended is None:
            self.source.end("closed")
        self.shutdown()
        self.server_close()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> "ViewServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

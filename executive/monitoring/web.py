"""The web view: a page on localhost showing a feed, updated by server-sent events.

Served with the standard library's ``http.server`` (no web framework):

================================  ==========================================================
``GET /``                         the page (``static/index.html``, ``app.js``, ``style.css``)
``GET /events``                   server-sent events: one ``data:`` line of
                                  ``{"status": ..., "snapshot": ...}`` per change of the feed
``GET /snapshot``                 the same object once (scripts, tests)
``POST /replay/<command>[?value]``  replay controls (play, pause, step, back, seek, ...);
                                  404 on a live feed: the live view is read-only
================================  ==========================================================

The page draws the tree as an indented list with statuses and the tip highlighted,
the ranking, the attempts and the outcome, from each event (see ``static/app.js``).
"""

from __future__ import annotations

import json
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any
from urllib.parse import parse_qs, urlparse

from executive.monitoring.publisher import SnapshotFeed
from executive.monitoring.replay import ReplayPlayer

STATIC = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/app.js": ("app.js", "text/javascript; charset=utf-8"),
    "/style.css": ("style.css", "text/css; charset=utf-8"),
}
# An SSE comment this often keeps proxies and the browser from timing the stream out.
_KEEPALIVE = 10.0


def _static(name: str) -> bytes:
    return resources.files("executive.monitoring").joinpath("static", name).read_bytes()


class _Handler(BaseHTTPRequestHandler):
    server: MonitorServer  # type: ignore[assignment]

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - http.server's name
        """Quiet: the terminal belongs to the command's own output."""

    def _send(self, status: HTTPStatus, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, payload: Any, status: HTTPStatus = HTTPStatus.OK) -> None:
        self._send(status, json.dumps(payload).encode(), "application/json")

    def do_GET(self) -> None:  # noqa: N802 - http.server's name
        path = urlparse(self.path).path
        if path in STATIC:
            name, content_type = STATIC[path]
            self._send(HTTPStatus.OK, _static(name), content_type)
        elif path == "/snapshot":
            _, snapshot, status = self.server.feed.read()
            self._json({"status": status, "snapshot": snapshot})
        elif path == "/events":
            self._events()
        else:
            self._send(HTTPStatus.NOT_FOUND, b"not found\n", "text/plain")

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        url = urlparse(self.path)
        player = self.server.player
        if player is None or not url.path.startswith("/replay/"):
            self._send(
                HTTPStatus.NOT_FOUND, b"no replay here: the live view is read-only\n", "text/plain"
            )
            return
        command = url.path.removeprefix("/replay/")
        values = parse_qs(url.query).get("value")
        try:
            status = player.command(command, float(values[0]) if values else None)
        except ValueError as error:
            self._json({"ok": False, "error": str(error)}, HTTPStatus.BAD_REQUEST)
            return
        self._json({"ok": True, "status": status})

    def _events(self) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "keep-alive")
        self.end_headers()
        feed, stopping = self.server.feed, self.server.stopping
        version = -1
        try:
            while not stopping.is_set():
                current = feed.wait(version, timeout=_KEEPALIVE)
                if current == version:
                    self.wfile.write(b": keepalive\n\n")
                else:
                    version, snapshot, status = feed.read()
                    data = json.dumps({"status": status, "snapshot": snapshot})
                    self.wfile.write(f"data: {data}\n\n".encode())
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError):
            return  # the page was closed


class MonitorServer(ThreadingHTTPServer):
    """The web view's HTTP server over one feed (and, for a replay, its player)."""

    daemon_threads = True

    def __init__(
        self,
        feed: SnapshotFeed,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        player: ReplayPlayer | None = None,
    ) -> None:
        self.feed = feed
        self.player = player
        self.stopping = threading.Event()
        super().__init__((host, port), _Handler)

    @property
    def url(self) -> str:
        """Where the page is."""
        host, port = self.server_address[:2]
        return f"http://{host}:{port}/"

    def start(self) -> threading.Thread:
        """Serve on a background thread."""
        thread = threading.Thread(target=self.serve_forever, name="monitor-web", daemon=True)
        thread.start()
        return thread

    def stop(self) -> None:
        """End the event streams and stop serving."""
        self.stopping.set()
        # Wake the streams waiting on the feed so they see ``stopping``.
        self.feed.set_status()
        self.shutdown()
        self.server_close()

"""HTTP plumbing of the web app: errors, JSON and file responses, bodies, routing, Host check.

:class:`RequestHandler` is the generic half of the server's request handler: it matches
the request path against the subclass's ``routes_get`` / ``routes_post`` (``(pattern,
name)`` pairs; a match calls ``get_<name>`` / ``post_<name>`` with the pattern's groups),
answers :class:`HTTPError` (and the app's other errors) as ``{"error": message}`` JSON,
rejects a ``Host`` header that is not the served address, sends JSON and files (with
``Range`` requests) and reads bodies up to a size limit. The routes themselves are in
:class:`dancegraph.web.server.Handler`.
"""

from __future__ import annotations

import json
import math
import os
import re
import urllib.parse
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import DanceGraphError
from .jobs import QueueFullError

if TYPE_CHECKING:
    from .app import DanceApp

__all__ = ["HTTPError", "RequestHandler", "CONTENT_TYPES"]

CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8", ".json": "application/json",
    ".wav": "audio/wav", ".bvh": "text/plain; charset=utf-8", ".mp4": "video/mp4",
    ".txt": "text/plain; charset=utf-8", ".png": "image/png",
}


class HTTPError(Exception):
    """An error answered to the client with a status and a one-line message."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = int(status)
        self.message = message


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return obj.name
    return obj


class RequestHandler(BaseHTTPRequestHandler):
    """Dispatches requests to ``get_*`` / ``post_*`` methods of a subclass (see above)."""

    server_version = "dancegraph"
    protocol_version = "HTTP/1.1"
    app: DanceApp  # set on the subclass made by make_server
    routes_get: tuple = ()   # (compiled pattern, name) pairs, set by the subclass
    routes_post: tuple = ()

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        if os.environ.get("DANCEGRAPH_WEB_LOG"):
            super().log_message(format, *args)

    # -- plumbing -----------------------------------------------------------------------
    def _dispatch(self, routes: tuple, method: str) -> None:
        try:
            self._check_host()
            self.app.housekeep()
            path = urllib.parse.urlsplit(self.path).path
            for pattern, name in routes:
                m = pattern.fullmatch(path)
                if m:
                    getattr(self, f"{method}_{name}")(*m.groups())
                    return
            raise HTTPError(404, f"not found: {path}")
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True
            return
        except HTTPError as exc:
            status, message = exc.status, exc.message
        except QueueFullError as exc:
            status, message = 503, str(exc)
        except DanceGraphError as exc:
            status, message = 422, str(exc)
        except Exception as exc:  # a bug: answer 500 and keep the trace in the log
            import traceback

            traceback.print_exc()
            status, message = 500, f"internal error: {type(exc).__name__}"
        if method == "post":
            self.close_connection = True  # the body may be unread: do not reuse the socket
        try:
            self._send_json({"error": message}, status)
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True

    def do_GET(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch(self.routes_get, "get")

    def do_HEAD(self) -> None:  # noqa: N802
        self._head_only = True
        self._dispatch(self.routes_get, "get")

    def do_POST(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch(self.routes_post, "post")

    def _check_host(self) -> None:
        host = self.app.config.host
        if host in ("0.0.0.0", "::", ""):
            return
        got = (self.headers.get("Host") or "").strip().lower()
        name = got.rsplit(":", 1)[0] if not got.endswith("]") else got
        if name not in {host.lower(), "localhost", "127.0.0.1", "[::1]"}:
            raise HTTPError(421, f"unexpected Host header {got!r}")

    def _send(self, body: bytes, status: int = 200, ctype: str = "application/json",
              headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("X-Content-Type-Options", "nosniff")
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not getattr(self, "_head_only", False):
            self.wfile.write(body)

    def _send_json(self, obj: Any, status: int = 200) -> None:
        body = json.dumps(_jsonable(obj)).encode("utf-8")
        self._send(body, status, "application/json", {"Cache-Control": "no-store"})

    def _send_file(self, path: Path, *, download: str | None = None) -> None:
        ctype = CONTENT_TYPES.get(path.suffix.lower(), "application/octet-stream")
        size = path.stat().st_size
        headers = {"Accept-Ranges": "bytes", "Cache-Control": "no-cache"}
        if download:
            headers["Content-Disposition"] = f'attachment; filename="{download}"'
        start, end, status = 0, size - 1, 200
        rng = self.headers.get("Range")
        m = re.fullmatch(r"bytes=(\d*)-(\d*)", rng.strip()) if rng else None
        if m and (m.group(1) or m.group(2)):
            if m.group(1):
                start = int(m.group(1))
                end = min(int(m.group(2)), size - 1) if m.group(2) else size - 1
            else:
                start = max(0, size - int(m.group(2)))
            if start > end or start >= size:
                self._send(b"", 416, ctype, {"Content-Range": f"bytes */{size}"})
                return
            status = 206
            headers["Content-Range"] = f"bytes {start}-{end}/{size}"
        length = end - start + 1
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(length))
        for k, v in headers.items():
            self.send_header(k, v)
        self.end_headers()
        if getattr(self, "_head_only", False):
            return
        with open(path, "rb") as f:
            f.seek(start)
            left = length
            while left > 0:
                chunk = f.read(min(1 << 16, left))
                if not chunk:
                    break
                self.wfile.write(chunk)
                left -= len(chunk)

    def _read_body(self, limit: int) -> bytes:
        n = self.headers.get("Content-Length")
        if n is None:
            self.close_connection = True
            raise HTTPError(411, "Content-Length required")
        try:
            size = int(n)
        except ValueError:
            self.close_connection = True
            raise HTTPError(400, "bad Content-Length") from None
        if size < 0 or size > limit:
            self.close_connection = True  # do not read a body we refuse
            raise HTTPError(413, f"request body larger than {limit / 1048576:g} MiB")
        data = bytearray()
        while len(data) < size:
            chunk = self.rfile.read(min(1 << 16, size - len(data)))
            if not chunk:
                raise HTTPError(400, "request body ended early")
            data += chunk
        return bytes(data)

    def _json_body(self) -> dict[str, Any]:
        raw = self._read_body(64 * 1024)
        try:
            obj = json.loads(raw.decode("utf-8") or "{}")
        except (UnicodeDecodeError, json.JSONDecodeError):
            raise HTTPError(400, "body is not JSON") from None
        if not isinstance(obj, dict):
            raise HTTPError(400, "body must be a JSON object")
        return obj

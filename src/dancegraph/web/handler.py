"""HTTP plumbing of the web app: the error table, request checks, JSON and file responses.

:class:`RequestHandler` is the generic half of the server's request handler: it matches
the request path against the subclass's ``routes`` (``(method, pattern, name)``; a match
calls ``<method>_<name>`` with the pattern's groups), answers errors as ``{"error":
message}`` JSON with the status from :data:`ERROR_STATUS` (the one table from error class
to HTTP status), sends JSON and files (with ``Range`` requests) and reads bodies up to a
size limit (uploads straight to a file, never whole into memory).

Every request passes three checks, in this order:

* **Access token** (only when the server listens beyond loopback): the URL ``serve``
  prints carries ``?token=``; the first request with it gets an HttpOnly, SameSite=Strict
  cookie, every later one must bring it (else 403). Anyone on the network who can reach
  the port would otherwise have the app.
* **Host header**: loopback names, the served name, ``--allow-host`` names and IP
  literals only (else 421): a DNS-rebinding page names its own domain here.
* **Cross-site request guard** for every state-changing request (POST, DELETE): it must
  carry ``X-DanceGraph-Token`` equal to the per-server token the page reads from
  ``/api/config`` (403 otherwise), and when the browser says where it comes from
  (``Sec-Fetch-Site``, ``Origin``) that must be this server. A custom header cannot be
  sent cross-origin without a CORS preflight, which this server never grants, and a page
  on another origin cannot read ``/api/config`` (same-origin policy; the Host check stops
  rebinding), so a forged ``text/plain`` or ``no-cors`` request never carries the token.
  The token, not the Origin check, is the guarantee: it holds also for browsers and
  proxies that drop ``Origin``, and the Origin/Sec-Fetch-Site check gives a clear message.

JSON bodies are parsed strictly (:meth:`RequestHandler._json_body`): an unknown key, a
non-finite number (``Infinity``, ``NaN``, ``1e400``) or nesting deeper than
:data:`MAX_JSON_DEPTH` is a 400 naming the field.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import math
import os
import re
import time
import traceback
import urllib.parse
from collections.abc import Iterable
from concurrent.futures import CancelledError
from http.server import BaseHTTPRequestHandler
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._params import unknown_name_error
from .._util import to_jsonable
from ..errors import (
    DanceGraphError,
    InputError,
    LibraryError,
    OutputExistsError,
    SearchError,
    ToolMissingError,
)
from .jobs import QueueFullError

if TYPE_CHECKING:
    from .app import DanceApp

__all__ = ["HTTPError", "RequestHandler", "CONTENT_TYPES", "ERROR_STATUS", "error_response",
           "error_fields",
           "TOKEN_HEADER", "page_text", "ACCESS_COOKIE", "MAX_JSON_DEPTH", "parse_json_object"]

CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8", ".json": "application/json",
    ".wav": "audio/wav", ".bvh": "text/plain; charset=utf-8", ".mp4": "video/mp4",
    ".txt": "text/plain; charset=utf-8", ".png": "image/png", ".flac": "audio/flac",
    ".ogg": "audio/ogg", ".mp3": "audio/mpeg",
}

TOKEN_HEADER = "X-DanceGraph-Token"
ACCESS_COOKIE = "dancegraph-access"
MAX_JSON_DEPTH = 8
LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "[::1]", "::1"})


class HTTPError(Exception):
    """An error answered to the client with a status and a one-line message."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = int(status)
        self.message = message


#: The one table from error class to HTTP status: the first class the error is an
#: instance of wins. :class:`HTTPError` carries its own status; anything not listed is a
#: bug (500, traceback in the log).
ERROR_STATUS: tuple[tuple[type[BaseException], int], ...] = (
    (QueueFullError, 503),      # the pool is full: try again later
    (CancelledError, 503),      # queued work dropped because the server is stopping
    (LibraryError, 503),        # the server has no usable motion library
    (ToolMissingError, 501),    # e.g. no ffmpeg for MP4 export
    (OutputExistsError, 409),
    (SearchError, 422),         # the song cannot be danced with this library
    (InputError, 422),          # the song or file itself is unusable
    (DanceGraphError, 422),
)


#: A clause of an error message that gives command-line advice (the page has its own).
_CLI_HINT = re.compile(r"\s*(?:;[^;]*?--[a-z][^;]*|\([^()]*--[a-z][^()]*\))(?=;|$)")
_FLAG = re.compile(r"(?<![\w-])--([a-z][a-z0-9-]*)")


def page_text(text: str) -> str:
    """An error message without command-line advice: clauses naming a flag are dropped
    and a flag left inside a sentence loses its dashes (the page maps the error's
    ``remedy`` key to its own fields).

    Examples
    --------
    >>> page_text("no beats detected (silent); give the tempo with --bpm B")
    'no beats detected (silent)'
    >>> page_text("no onsets to start a --bpm grid from (silent?)")
    'no onsets to start a bpm grid from (silent?)'
    """
    return _FLAG.sub(r"\1", _CLI_HINT.sub("", text)).strip()


def error_fields(exc: BaseException, work: Path | None = None) -> dict[str, Any]:
    """``{"error": message}`` plus the error's ``reason`` and ``remedy`` key when it has
    them (:mod:`dancegraph.errors`). A message about a file in the server's own ``work``
    folder is given without that path (the page knows the song by its name)."""
    message = str(exc)
    path = getattr(exc, "path", None)
    reason = getattr(exc, "reason", None)
    if work is not None and isinstance(path, str) and isinstance(reason, str) and reason:
        try:
            inside = Path(path).resolve().is_relative_to(work.resolve())
        except OSError:
            inside = False
        if inside:
            message = reason
    body: dict[str, Any] = {"error": message}
    for key in ("reason", "remedy"):
        value = getattr(exc, key, None)
        if isinstance(value, str) and value:
            body[key] = value
    return body


def error_response(exc: BaseException, work: Path | None = None) -> tuple[int, dict[str, Any]]:
    """The status (from :data:`ERROR_STATUS`) and JSON body (:func:`error_fields`) for an
    error raised while answering a request."""
    if isinstance(exc, HTTPError):
        return exc.status, {"error": exc.message}
    for cls, status in ERROR_STATUS:
        if isinstance(exc, cls):
            return status, error_fields(exc, work)
    return 500, {"error": f"internal error: {type(exc).__name__}"}


# -- strict JSON ---------------------------------------------------------------------------
class _Bad:
    """A JSON number that is not a finite float (kept to name its field)."""

    def __init__(self, text: str) -> None:
        self.text = text


def _parse_float(text: str) -> float | _Bad:
    value = float(text)
    return value if math.isfinite(value) else _Bad(text)


def _find_bad(obj: Any, where: str) -> tuple[str, str] | None:
    if isinstance(obj, _Bad):
        return where, obj.text
    if isinstance(obj, dict):
        items: Iterable = obj.items()
    elif isinstance(obj, list):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(obj))
        for w, v in items:
            found = _find_bad(v, w)
            if found:
                return found
        return None
    else:
        return None
    for k, v in items:
        found = _find_bad(v, f"{where}.{k}" if where else str(k))
        if found:
            return found
    return None


def _depth_field(text: str, limit: int) -> str | None:
    """The top-level key under which ``text`` nests deeper than ``limit`` (None: fine)."""
    depth, in_str, esc, start, last, key = 0, False, False, 0, "", ""
    for i, ch in enumerate(text):
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
                last = text[start + 1:i]
            continue
        if ch == '"':
            in_str, start = True, i
        elif ch == ":" and depth == 1:
            key = last
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return key or "(body)"
        elif ch in "]}":
            depth -= 1
    return None


def parse_json_object(raw: bytes, fields: Iterable[str], kind: str) -> dict[str, Any]:
    """Parse a request body as a JSON object of known ``fields`` only.

    Parameters
    ----------
    raw : bytes
        The body (empty means ``{}``).
    fields : iterable of str
        The valid top-level keys.
    kind : str
        What the body is (``"dance request"``), for the unknown-key message.

    Returns
    -------
    dict

    Raises
    ------
    HTTPError
        400 naming the field: not JSON, not an object, an unknown key (with the nearest
        valid one), a non-finite number, or nesting deeper than :data:`MAX_JSON_DEPTH`.

    Examples
    --------
    >>> parse_json_object(b'{"seed": 3}', ["song", "seed"], "dance request")
    {'seed': 3}
    >>> parse_json_object(b'{"sed": 3}', ["song", "seed"], "dance request")
    Traceback (most recent call last):
        ...
    dancegraph.web.handler.HTTPError: unknown dance request parameter 'sed' (did you mean 'seed'?)
    >>> parse_json_object(b'{"seed": 1e400}', ["seed"], "dance request")
    Traceback (most recent call last):
        ...
    dancegraph.web.handler.HTTPError: field 'seed': 1e400 is not a finite number
    """
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise HTTPError(400, "body is not UTF-8 JSON") from None
    deep = _depth_field(text, MAX_JSON_DEPTH)
    if deep is not None:
        raise HTTPError(400, f"field {deep!r}: nested deeper than {MAX_JSON_DEPTH} levels")
    try:
        obj = json.loads(text or "{}", parse_float=_parse_float, parse_constant=_Bad)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise HTTPError(400, f"body is not JSON ({getattr(exc, 'msg', exc)})") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise HTTPError(400, f"body has an unreadable number ({exc})") from None
    if not isinstance(obj, dict):
        raise HTTPError(400, "body must be a JSON object")
    valid = list(fields)
    for key in obj:
        if key not in valid:
            raise HTTPError(400, str(unknown_name_error(kind, key, valid)))
    bad = _find_bad(obj, "")
    if bad is not None:
        raise HTTPError(400, f"field {bad[0]!r}: {bad[1]} is not a finite number")
    return obj


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name.strip("[]"))
    except ValueError:
        return False
    return True


# -- the handler ---------------------------------------------------------------------------
class RequestHandler(BaseHTTPRequestHandler):
    """Dispatches requests to ``get_*`` / ``post_*`` / ``delete_*`` methods of a subclass."""

    server_version = "dancegraph"
    protocol_version = "HTTP/1.1"
    timeout = 20.0           # seconds a client may stay silent (slow clients are dropped)
    app: DanceApp            # set on the subclass made by make_server
    routes: tuple = ()       # (method, compiled pattern, name), set by the subclass

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        if os.environ.get("DANCEGRAPH_WEB_LOG"):
            super().log_message(format, *args)

    # -- dispatch -----------------------------------------------------------------------
    def _dispatch(self, method: str) -> None:
        self._t_start, self._c_start = time.perf_counter(), time.thread_time()
        self._set_cookie: str | None = None
        try:
            url = urllib.parse.urlsplit(self.path)
            self._check_host()
            self._check_access(url)
            if method in ("post", "delete"):
                self._check_same_site()
            self.app.housekeep()
            for verb, pattern, name in self.routes:
                if verb != method:
                    continue
                m = pattern.fullmatch(url.path)
                if m:
                    getattr(self, f"{method}_{name}")(*m.groups())
                    return
            allowed = sorted({v.upper() for v, p, _ in self.routes if p.fullmatch(url.path)})
            if allowed:
                raise HTTPError(405, f"{method.upper()} not allowed here "
                                     f"(use {', '.join(allowed)})")
            raise HTTPError(404, f"not found: {url.path}")
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True
            return
        except Exception as exc:
            status, body = error_response(exc, self.app.work)
            if status == 500:  # a bug: keep the trace in the log
                traceback.print_exc()
        if method != "get":
            self.close_connection = True  # the body may be unread: do not reuse the socket
        try:
            self._send_json(body, status)
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            self.close_connection = True

    def do_GET(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch("get")

    def do_HEAD(self) -> None:  # noqa: N802
        self._head_only = True
        self._dispatch("get")

    def do_POST(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch("post")

    def do_DELETE(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch("delete")

    def do_PUT(self) -> None:  # noqa: N802
        self._head_only = False
        self._dispatch("put")    # no route takes it: 405 naming the methods that do

    do_PATCH = do_PUT
    do_OPTIONS = do_PUT          # no CORS preflight is ever granted

    def send_error(self, code: int, message: str | None = None,
                   explain: str | None = None) -> None:
        """Errors found before a request reaches :meth:`_dispatch` (a bad request line,
        too many headers, a URI too long, a method without a ``do_`` handler) answered
        as ``{"error": message}`` JSON like every other error, not the base class's
        HTML page."""
        self.close_connection = True
        text = message or self.responses.get(code, ("error",))[0]
        self.log_error("code %d, message %s", code, text)
        body = json.dumps({"error": text}).encode("utf-8")
        try:
            self.send_response(code, message)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self._common_headers()
            self.end_headers()
            if self.command != "HEAD" and code >= 200 and code not in (204, 304):
                self.wfile.write(body)
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            pass

    # -- checks -------------------------------------------------------------------------
    def _host_name(self) -> str:
        got = (self.headers.get("Host") or "").strip().lower()
        return got.rsplit(":", 1)[0] if not got.endswith("]") else got

    def _check_host(self) -> None:
        cfg = self.app.config
        name = self._host_name()
        allowed = LOOPBACK_NAMES | {cfg.host.lower()} | {h.lower() for h in cfg.allow_hosts}
        if name in allowed:
            return
        if not self.app.loopback_only and _is_ip(name):
            return  # an IP literal cannot be rebound to another site's name
        raise HTTPError(421, f"unexpected Host header {name!r}"
                             + ("" if self.app.loopback_only else
                                " (name it with serve --allow-host)"))

    def _check_access(self, url: urllib.parse.SplitResult) -> None:
        token = self.app.access_token
        if token is None:
            return
        query = urllib.parse.parse_qs(url.query).get("token", [""])[0]
        if query and hmac.compare_digest(query, token):
            self._set_cookie = (f"{ACCESS_COOKIE}={token}; HttpOnly; SameSite=Strict; "
                                "Path=/")
            return
        for part in (self.headers.get("Cookie") or "").split(";"):
            k, _, v = part.strip().partition("=")
            if k == ACCESS_COOKIE and hmac.compare_digest(v, token):
                return
        raise HTTPError(403, "this server needs its access token: open the URL "
                             "`dancegraph serve` printed (…/?token=…)")

    def _check_same_site(self) -> None:
        site = self.headers.get("Sec-Fetch-Site")
        if site is not None and site not in ("same-origin", "none"):
            raise HTTPError(403, f"cross-site request refused (Sec-Fetch-Site: {site})")
        origin = self.headers.get("Origin")
        if origin is not None:
            o = urllib.parse.urlsplit(origin)
            host = (self.headers.get("Host") or "").strip().lower()
            if o.scheme != "http" or o.netloc.lower() != host:
                raise HTTPError(403, f"cross-site request refused (Origin: {origin})")
        got = self.headers.get(TOKEN_HEADER) or ""
        if not hmac.compare_digest(got, self.app.csrf_token):
            raise HTTPError(403, f"missing or wrong {TOKEN_HEADER} header (the page "
                                 "sends the token it reads from /api/config)")

    # -- responses ----------------------------------------------------------------------
    def _send(self, body: bytes, status: int = 200, ctype: str = "application/json",
              headers: dict[str, str] | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self._common_headers()
        for k, v in (headers or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not getattr(self, "_head_only", False):
            self.wfile.write(body)

    def _common_headers(self) -> None:
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("X-Frame-Options", "DENY")
        self.send_header("Referrer-Policy", "no-referrer")
        if self.close_connection:
            self.send_header("Connection", "close")
        if getattr(self, "_set_cookie", None):
            self.send_header("Set-Cookie", self._set_cookie)

    def _send_json(self, obj: Any, status: int = 200) -> None:
        body = json.dumps(to_jsonable(obj), allow_nan=False).encode("utf-8")
        self._send(body, status, "application/json", {"Cache-Control": "no-store"})

    def _send_file(self, path: Path, *, download: str | None = None) -> None:
        ctype = CONTENT_TYPES.get(path.suffix.lower(), "application/octet-stream")
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise HTTPError(404, f"not found: {path.name}") from None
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
        self._common_headers()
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

    # -- bodies -------------------------------------------------------------------------
    def _body_size(self, limit: int) -> int:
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
        return size

    def _read_chunks(self, size: int) -> Iterable[bytes]:
        left = size
        while left > 0:
            chunk = self.rfile.read(min(1 << 16, left))
            if not chunk:
                self.close_connection = True
                raise HTTPError(400, "request body ended early")
            left -= len(chunk)
            yield chunk

    def _read_body(self, limit: int) -> bytes:
        return b"".join(self._read_chunks(self._body_size(limit)))

    def _read_body_to(self, path: Path, limit: int) -> int:
        """Stream the body into ``path`` (never held whole in memory); its size."""
        size = self._body_size(limit)
        with open(path, "wb") as f:
            for chunk in self._read_chunks(size):
                f.write(chunk)
        return size

    def _json_body(self, fields: Iterable[str], kind: str) -> dict[str, Any]:
        return parse_json_object(self._read_body(64 * 1024), fields, kind)

"""The dashboard's web server: Starlette on uvicorn, bound to loopback unless told."""

from __future__ import annotations

import errno
import html
import ipaddress
import json
import logging
import math
import os
import secrets
import socket
import threading
import time
from pathlib import Path

from sphbench.dashboard.live import LiveRun
from sphbench.dashboard.page import PAGE
from sphbench.ground.errors import ConfigError, RunFileError, SphbenchError
from sphbench.outputs.results import clean_json

log = logging.getLogger(__name__)


def plotly_js() -> Path:
    """plotly.min.js as the plotly package ships it."""
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}
COOKIE = "sphbench_token"


CONFIRM_HEADER = "x-sphbench-confirm"  # the page's per-server token for a turn's POST


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or address, IPv6 in brackets or not) is this machine's
    loopback: ``localhost`` or an address in 127.0.0.0/8 or ::1, matched as an address,
    never as a prefix (``127.0.0.1.attacker.example`` is not loopback)."""
    name = host.strip()
    if name.startswith("[") and name.endswith("]"):
        name = name[1:-1]
    if name == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def same_secret(given: str, secret: str) -> bool:
    """Constant-time comparison of a request's string (any characters) with a secret."""
    return secrets.compare_digest(given.encode("utf-8", "surrogateescape"),
                                  secret.encode("utf-8"))


class Guard:
    """ASGI middleware in front of the dashboard. On loopback, only requests whose Host
    header names loopback pass (a DNS-rebinding page on another site names its own host);
    bound beyond loopback, every request must carry the token printed at start (in the URL
    the first time, then in a cookie the page sets)."""

    def __init__(self, app, token: str | None) -> None:
        self.app = app
        self.token = token

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        from starlette.requests import Request
        from starlette.responses import PlainTextResponse

        req = Request(scope)
        if self.token is None:
            host = (req.headers.get("host") or "").strip()
            name = host.split("]")[0] + "]" if host.startswith("[") else host.rsplit(":", 1)[0]
            if not is_loopback(name):
                return await PlainTextResponse(
                    f"this dashboard answers to 127.0.0.1 and localhost, not {host!r}\n",
                    status_code=421)(scope, receive, send)
        elif not (same_secret(req.query_params.get("token", ""), self.token)
                  or same_secret(req.cookies.get(COOKIE, ""), self.token)):
            return await PlainTextResponse("a token is needed: open the URL sphbench watch "
                                           "printed\n", status_code=403)(scope, receive, send)
        return await self.app(scope, receive, send)


SUMMARY_EVERY_S = 30.0  # least time between two analyses of a file being written (s)


def _identity(path: Path) -> tuple[int, int, int] | None:
    """(inode, size, mtime ns) of the file, None when it is gone."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def make_app(path: Path, token: str | None = None, operator=None):
    """The Starlette application for the run file at ``path`` (``token``: required of every
    request, for a dashboard bound beyond loopback). ``operator`` (acquire --watch of a
    position program: sphbench.acquisition.operators.TerminalOperator) adds the button that
    confirms a turn of the bench: GET /api/operator says which position is awaited, POST
    /api/operator/confirm confirms it, from the loopback interface (or, bound beyond it,
    with the token)."""
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, HTMLResponse, JSONResponse, Response
    from starlette.routing import Route

    lock = threading.Lock()
    # a turn is confirmed only by a POST that carries this token in a header: only the
    # page this server sent knows it (another site's page can neither read it nor send a
    # custom header without a preflight this server never grants)
    confirm_token = secrets.token_urlsafe(16)
    # the watched file's identity (inode and run start): a file replaced by another is read
    # afresh, never the old one's results with the new one's metadata
    state: dict = {"live": None, "inode": None, "start": None, "summary": None}

    def gone() -> JSONResponse:
        return JSONResponse({"error": f"{path}: the run file is gone (moved or deleted); "
                                      "sphbench watch shows nothing more"}, status_code=404)

    def current_live() -> LiveRun | None:
        ident = _identity(path)
        if ident is None:
            return None
        if state["live"] is None or state["inode"] != ident[0]:
            state.update(live=LiveRun(path), inode=ident[0], summary=None, start=None)
        return state["live"]

    def page(request):
        if _identity(path) is None:
            return HTMLResponse(f"<!doctype html><title>gone</title><h1>{html.escape(str(path))}: "
                                "the run file is gone</h1>", status_code=404)
        response = HTMLResponse(PAGE.replace("{{FILE}}", html.escape(str(path)))
                                .replace("{{CONFIRM}}", confirm_token))
        if token is not None:
            response.set_cookie(COOKIE, token, httponly=True, samesite="strict")
        return response

    def script(request):
        return FileResponse(plotly_js(), media_type="application/javascript")

    def api_live(request):
        with lock:
            live = current_live()
            if live is None:
                return gone()
            try:
                live.refresh()
            except RunFileError as exc:
                return JSONResponse({"error": str(exc)}, status_code=409)
            except (ValueError, TypeError, KeyError, OSError) as exc:
                # a file that does not hold what its schema says: one line, never a 500
                return JSONResponse({"error": f"{path}: not a readable sphbench run file "
                                              f"({type(exc).__name__}: {exc})"},
                                    status_code=409)
            start = live.attrs.get("start_utc")
            if state["start"] is not None and start != state["start"]:
                # another run under the same inode (rewritten in place): start again
                state.update(live=LiveRun(path), summary=None)
                live = state["live"]
                live.refresh()
            state["start"] = start
            payload = live.payload()
            _one_period(payload["status"], state["summary"])
            body = json.dumps(clean_json(payload))
        return Response(body, media_type="application/json")

    def api_summary(request):
        from sphbench.analysis.pipeline import analyze_run
        from sphbench.outputs.results import to_json

        # one analysis per state of the file, shared by every client: a burst of requests
        # costs one analysis, not one each
        with lock:
            ident = _identity(path)
            if ident is None:
                return gone()
            cached = state["summary"]
            # a run being written changes with every flush: analysed again at most every
            # SUMMARY_EVERY_S (a week-long file takes seconds to analyse)
            fresh = cached is not None and (
                cached[0] == ident or (time.monotonic() - cached[2] < SUMMARY_EVERY_S
                                       and cached[0][0] == ident[0]))
            if not fresh:
                try:
                    data = clean_json(to_json(analyze_run(path, predict=False)))
                except SphbenchError as exc:
                    return JSONResponse({"error": str(exc)}, status_code=409)
                state["summary"] = cached = (ident, json.dumps(data), time.monotonic(), data)
        return Response(cached[1], media_type="application/json")

    def api_operator(request):
        return JSONResponse({"awaiting": None if operator is None else operator.awaiting})

    def api_confirm(request):
        client = request.client.host if request.client else ""
        if operator is None:
            return JSONResponse({"error": "no position program on this dashboard"},
                                status_code=404)
        if token is None and not is_loopback(client):
            return JSONResponse({"error": "a turn is confirmed from the bench's own machine"},
                                status_code=403)
        origin = request.headers.get("origin")
        own = f"http://{request.headers.get('host', '')}"
        if (origin is not None and origin != own) or request.headers.get(
                "sec-fetch-site", "same-origin") != "same-origin":
            return JSONResponse({"error": "a turn is confirmed from the dashboard's own page, "
                                          f"not from {origin or 'another site'}"},
                                status_code=403)
        if not same_secret(request.headers.get(CONFIRM_HEADER, ""), confirm_token):
            return JSONResponse({"error": "a turn is confirmed with the dashboard's button "
                                          "(its page carries the token this needs)"},
                                status_code=403)
        position = operator.awaiting
        if position is None:
            return JSONResponse({"error": "no turn is awaited"}, status_code=409)
        operator.confirm()
        return JSONResponse({"confirmed": position})

    app = Starlette(routes=[Route("/", page), Route("/plotly.min.js", script),
                            Route("/api/live", api_live), Route("/api/summary", api_summary),
                            Route("/api/operator", api_operator),
                            Route("/api/operator/confirm", api_confirm, methods=["POST"])])
    return Guard(app, token)


def _one_period(status: dict, cached) -> None:
    """The status's T* is the analysis' own (in the reference's seconds where the run has a
    PPS, as ``analyze`` and /api/summary give it), once an analysis of the file exists; until
    then the running fit's, in counter seconds, and said so. ``period_counter_s`` keeps the
    running fit's beside it."""
    status["period_counter_s"] = status.get("period_s")
    status["period_timebase"] = "counter"
    if cached is None:
        return
    summary = cached[3]
    period = summary.get("period_s")
    if isinstance(period, float) and math.isfinite(period):
        status["period_s"] = period
        status["frequency_hz"] = 1.0 / period
        status["period_timebase"] = (summary.get("timebase") or {}).get("source", "counter")
        status["period_of_analysis"] = True
        # a sweep's or a program's period_s is a fit across its steps: said so on the page
        status["period_spans_steps"] = summary.get("headline") is not None


def listen(host: str, port: int) -> socket.socket:
    """A socket bound and listening on ``host:port``: a port that is taken or out of range
    is a one-line ConfigError here, before any URL is printed or any run started."""
    if not 0 < port < 65536:
        raise ConfigError(f"port {port}: must be 1 to 65535")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ConfigError(f"--host {host}: not an address of this machine ({exc.strerror})") from None
    family, _, _, _, address = infos[0]
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind(address)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise ConfigError(f"port {port} on {host} is in use by another program; choose "
                              "another with --port (or --watch PORT)") from None
        raise ConfigError(f"cannot listen on {host}:{port} ({exc.strerror})") from None
    return sock


class Dashboard:
    """The server in a thread of its own (``acquire --watch``), or in the foreground. The
    port is taken when the object is made, so a busy one fails before anything else."""

    def __init__(self, path: Path, host: str = "127.0.0.1", port: int = 8050,
                 sock: socket.socket | None = None, operator=None) -> None:
        import uvicorn

        self.socket = sock if sock is not None else listen(host, port)
        # beyond loopback anyone on the network could read the run: a token is required
        self.token = None if is_loopback(host) else secrets.token_urlsafe(16)
        config = uvicorn.Config(make_app(Path(path), self.token, operator), host=host, port=port,
                                log_level="warning", access_log=False, lifespan="off")
        self.server = uvicorn.Server(config)
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{port}/" + (f"?token={self.token}" if self.token else "")
        self._thread: threading.Thread | None = None

    def run(self) -> None:
        """Serve until interrupted (Ctrl-C)."""
        try:
            self.server.run(sockets=[self.socket])
        finally:
            self.socket.close()

    def start(self) -> Dashboard:
        self._thread = threading.Thread(target=self.run, name="dashboard", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10)
        self.socket.close()

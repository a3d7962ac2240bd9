"""The dashboard's web server: Starlette on uvicorn, bound to loopback unless told."""

from __future__ import annotations

import errno
import html
import json
import logging
import socket
import threading
from pathlib import Path

from sphbench.dashboard.live import LiveRun
from sphbench.dashboard.page import PAGE
from sphbench.errors import ConfigError
from sphbench.results import clean_json

log = logging.getLogger(__name__)


def plotly_js() -> Path:
    """plotly.min.js as the plotly package ships it."""
    import plotly

    return Path(plotly.__file__).parent / "package_data" / "plotly.min.js"


def make_app(path: Path):
    """The Starlette application for the run file at ``path``."""
    from starlette.applications import Starlette
    from starlette.responses import FileResponse, HTMLResponse, Response
    from starlette.routing import Route

    live = LiveRun(path)
    lock = threading.Lock()

    def page(request):
        return HTMLResponse(PAGE.replace("{{FILE}}", html.escape(str(path))))

    def script(request):
        return FileResponse(plotly_js(), media_type="application/javascript")

    def api_live(request):
        with lock:
            live.refresh()
            body = json.dumps(clean_json(live.payload()))
        return Response(body, media_type="application/json")

    def api_summary(request):
        from sphbench.analyze import analyze_run
        from sphbench.results import to_json

        with lock:
            data = clean_json(to_json(analyze_run(path, predict=False)))
        return Response(json.dumps(data), media_type="application/json")

    return Starlette(routes=[Route("/", page), Route("/plotly.min.js", script),
                             Route("/api/live", api_live), Route("/api/summary", api_summary)])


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
                 sock: socket.socket | None = None) -> None:
        import uvicorn

        self.socket = sock if sock is not None else listen(host, port)
        config = uvicorn.Config(make_app(Path(path)), host=host, port=port, log_level="warning",
                                access_log=False, lifespan="off")
        self.server = uvicorn.Server(config)
        shown = f"[{host}]" if ":" in host else host
        self.url = f"http://{shown}:{port}/"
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

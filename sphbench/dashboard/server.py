"""The dashboard's web server: Starlette on uvicorn, bound to loopback unless told."""

from __future__ import annotations

import json
import logging
import threading
from pathlib import Path

from sphbench.analyze import clean_json
from sphbench.dashboard.live import LiveRun
from sphbench.dashboard.page import PAGE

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
        return HTMLResponse(PAGE.replace("{{FILE}}", str(path)))

    def script(request):
        return FileResponse(plotly_js(), media_type="application/javascript")

    def api_live(request):
        with lock:
            live.refresh()
            body = json.dumps(clean_json(live.payload()))
        return Response(body, media_type="application/json")

    def api_summary(request):
        from sphbench.analyze import analyze_run, to_json

        with lock:
            data = clean_json(to_json(analyze_run(path, predict=False)))
        return Response(json.dumps(data), media_type="application/json")

    return Starlette(routes=[Route("/", page), Route("/plotly.min.js", script),
                             Route("/api/live", api_live), Route("/api/summary", api_summary)])


class Dashboard:
    """The server in a thread of its own (``acquire --watch``), or in the foreground."""

    def __init__(self, path: Path, host: str = "127.0.0.1", port: int = 8050) -> None:
        import uvicorn

        config = uvicorn.Config(make_app(Path(path)), host=host, port=port, log_level="warning",
                                access_log=False, lifespan="off")
        self.server = uvicorn.Server(config)
        self.url = f"http://{host}:{port}/"
        self._thread: threading.Thread | None = None

    def run(self) -> None:
        """Serve until interrupted (Ctrl-C)."""
        self.server.run()

    def start(self) -> Dashboard:
        self._thread = threading.Thread(target=self.server.run, name="dashboard", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10)

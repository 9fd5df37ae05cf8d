"""The operator console's web server: FastAPI on uvicorn, in a thread of the console node.

Why FastAPI + uvicorn and a small page of our own rather than a UI framework: the page is one HTML
file and one script (hexapod_ros/console_static/), with no build step and nothing fetched from the
internet at run time (a shop-floor machine is often offline); the server pushes one JSON snapshot per
update over a WebSocket, which keeps the console's CPU a few per cent of a core (a framework that
keeps a server-side copy of every widget and diffs it pays per widget and per client); and every
command is one JSON POST that a test or a script can send as the page does.

Routes:
  GET  /                 the page
  GET  /static/<file>    its script and style
  GET  /api/state        the newest snapshot (JSON)
  GET  /api/csv          ?signals=a,b&seconds=S: a time window of the signals (CSV download)
  POST /api/command      {"command": ..., fields}; header X-Hexapod-Token when the policy needs it
  WS   /ws               snapshots as they are made (each driver state, at most `update_rate`)

Cross-site protection: a command must be `application/json` (a cross-origin page then needs a CORS
pre-flight, which this server never grants), a request carrying an Origin must come from this
server's own origin, and, bound to loopback, the Host header must name a loopback host (DNS
rebinding).
"""

from __future__ import annotations

import asyncio
import socket
import threading
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles

from hexapod_ros.core.errors import AccessError, BusyError, ConfigurationError, HexapodError
from hexapod_ros.json_out import json_safe

STATIC = Path(__file__).resolve().parent.parent / "console_static"
LOOPBACK_HOSTS = {"127.0.0.1", "localhost", "[::1]", "::1"}


class ConsoleServer:
    """uvicorn serving the console's app on a socket bound here (a port in use is a clear error)."""

    def __init__(self, console: Any, host: str, port: int) -> None:
        import uvicorn

        self.console = console
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.sock = socket.socket(family, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise ConfigurationError(f"operator console: cannot serve on {host}:{port} ({exc.strerror})") from None
        self.sock.listen(64)
        self.sock.setblocking(False)
        self.host = host
        self.port = int(self.sock.getsockname()[1])
        self.queues: set[asyncio.Queue[str]] = set()
        self._floor: asyncio.Task[None] | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.app = make_app(self)
        config = uvicorn.Config(self.app, log_level="warning", lifespan="off", ws_ping_interval=20.0,
                                access_log=False, ws_per_message_deflate=False)
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self._serve, name="console-web", daemon=True)

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{h}:{self.port}/"

    def _serve(self) -> None:
        self.server.run(sockets=[self.sock])

    def start(self) -> None:
        self.thread.start()

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=3.0)
        self.sock.close()

    def publish(self, text: str) -> None:
        """A new snapshot for every connected page (from another thread; a slow page skips snapshots)."""
        loop = self.loop
        if loop is not None and self.queues:
            loop.call_soon_threadsafe(self.fan_out, text)

    def start_floor(self) -> None:
        """While a page is open, the console's `refresh` in this loop (no ROS timer)."""
        if self._floor is None or self._floor.done():
            self._floor = asyncio.get_running_loop().create_task(self._keep_floor())

    async def _keep_floor(self) -> None:
        wait = 0.0
        while self.queues:
            await asyncio.sleep(wait)
            if not self.queues:
                break
            try:
                wait = self.console.refresh()
            except Exception:  # a bug: logged with its traceback, the page keeps its last snapshot
                import traceback

                self.console.get_logger().error(f"snapshot failed (a bug):\n{traceback.format_exc()}")
                wait = 1.0

    def fan_out(self, text: str) -> None:
        for q in list(self.queues):
            if q.full():
                q.get_nowait()
            q.put_nowait(text)

    def origin_ok(self, headers: Any) -> bool:
        """Same-origin requests only, and a loopback Host when bound to loopback (DNS rebinding)."""
        host = headers.get("host", "")
        if self.console.access.needs_token is False:
            name = host.rsplit(":", 1)[0] if not host.startswith("[") else host.split("]")[0] + "]"
            if name not in LOOPBACK_HOSTS:
                return False
        origin = headers.get("origin")
        if origin is None:
            return True
        return bool(urlsplit(origin).netloc == host)


def make_app(srv: ConsoleServer) -> Any:
    app = FastAPI(title="hexapod_ros operator console", docs_url=None, redoc_url=None, openapi_url=None)
    app.mount("/static", StaticFiles(directory=str(STATIC)), name="static")
    console = srv.console

    def refused(status: int, text: str) -> Response:
        return JSONResponse({"ok": False, "message": text}, status_code=status)

    @app.middleware("http")
    async def same_origin(request: Request, call_next: Any) -> Any:
        if not srv.origin_ok(request.headers):
            return refused(403, "cross-origin request refused")
        return await call_next(request)

    @app.get("/")
    def index() -> Any:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    def state() -> Any:
        return JSONResponse(json_safe(console.snapshot()))

    @app.get("/api/csv")
    def csv(signals: str = "leg_lengths", seconds: float = 60.0) -> Any:
        try:
            text = console.csv([s for s in signals.split(",") if s], seconds)
        except HexapodError as exc:
            return refused(400, str(exc))
        return PlainTextResponse(text, media_type="text/csv", headers={
            "Content-Disposition": f'attachment; filename="hexapod_signals_{int(seconds)}s.csv"'})

    @app.post("/api/command")
    def command(request: Request, body: dict[str, Any]) -> Any:
        # FastAPI has parsed a JSON body (anything else is a 422); the content type must say JSON
        if not request.headers.get("content-type", "").startswith("application/json"):
            return refused(415, "commands are application/json")
        try:
            out = console.command(body, request.headers.get("x-hexapod-token"))
        except AccessError as exc:
            return refused(401 if "token" in str(exc) else 403, str(exc))
        except BusyError as exc:  # one motion at a time: the cell is busy, the request was fine
            return refused(409, str(exc))
        except HexapodError as exc:
            return refused(400, str(exc))
        except Exception as exc:  # a bug: logged with its traceback, answered, and the console keeps serving
            import traceback

            console.get_logger().error(f"command {body.get('command')!r} failed (a bug):\n{traceback.format_exc()}")
            return refused(500, f"internal error in '{body.get('command')}': {type(exc).__name__}: {exc}")
        return JSONResponse(json_safe(out))

    @app.websocket("/ws")
    async def ws(websocket: WebSocket) -> None:
        if not srv.origin_ok(websocket.headers):
            await websocket.close(code=1008)
            return
        await websocket.accept()
        q: asyncio.Queue[str] = asyncio.Queue(maxsize=1)
        srv.queues.add(q)
        srv.loop = asyncio.get_running_loop()
        srv.start_floor()
        try:
            while True:
                text = await q.get()
                await websocket.send_text(text)
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass
        finally:
            srv.queues.discard(q)

    return app

"""The dashboard web server: FastAPI app, one WebSocket of live messages, the Record API.

Everything the page needs is served from the package (``static/``); the page loads nothing from
the network. The server binds 127.0.0.1 unless told otherwise.

Live data flow: the source thread (:class:`~waveman.dashboard.live.SourceRunner`) -> the
:class:`~waveman.dashboard.live.LiveProcessor` (and, while recording, the
:class:`~waveman.dashboard.collect.CollectionSession`) -> JSON text -> the event loop's
:class:`~waveman.dashboard.hub.Hub` -> one latest-value slot per client per channel -> the
client's sender task. A slow browser therefore sees fewer frames, never a growing queue.

The ``link`` channel carries the radar and robot link states (:mod:`~waveman.dashboard.links`,
:class:`~waveman.dashboard.robot_link.RobotLink`) every :data:`LINK_PERIOD_S`.

HTTP API: ``GET /api/layout`` (field of view, P1-P6, trail length, range-Doppler axes),
``GET /api/status`` (clients, tasks, drops, links),
``GET /api/record``, ``POST /api/record/start`` (JSON plan), ``POST /api/record/accept|redo|stop``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import threading
import time
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from fastapi import FastAPI, HTTPException, Request, WebSocket
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.websockets import WebSocketDisconnect

from ..radar.config import RadarConfig
from ..runtime.serve import Heartbeat
from .collect import CollectionPlan, CollectionSession, check_output
from .hub import ClientSlot, Hub
from .layout import room_layout
from .links import radar_link
from .live import FeatureView, LiveProcessor, SourceRunner, dumps
from .rangedoppler import RangeDopplerConfig, RangeDopplerMap
from .robot_link import RobotLink

log = logging.getLogger("waveman.dashboard")

STATIC_DIR = Path(str(resources.files("waveman.dashboard") / "static"))

#: A recording's file name from the page: a plain name, kept inside the record folder.
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,120}\.h5$")

#: Host names a loopback-bound dashboard answers to.
LOOPBACK_NAMES = ("127.0.0.1", "localhost", "::1", "[::1]")

#: Seconds between two robot state polls.
ROBOT_POLL_S = 0.25
#: Seconds between two link-state messages.
LINK_PERIOD_S = 0.25
#: Past frames the point-cloud views show behind the current one, fading (``--trail-frames``).
TRAIL_FRAMES = 8
MAX_TRAIL_FRAMES = 100


class Dashboard:
    """One live dashboard: a frame source, the recogniser, the optional robot and the web app.

    ``source_factory()`` opens the frame source when the server starts; ``segmenter_factory()``
    makes a fresh gesture segmenter (one per recording, and the live one without a model);
    ``recogniser_factory()`` makes the runtime's Recogniser (segmenter + pipeline + rejection);
    ``sender`` (a robot.protocol.Sender) sends accepted gestures and heartbeats to a bridge;
    ``robot_state()`` returns the robot bridge's state as a dict (polled in a worker thread).
    ``trail_frames``: past frames drawn, fading, behind the current one (0 to
    :data:`MAX_TRAIL_FRAMES`); ``range_doppler``: the range-Doppler view's axes and half-life
    (default: the radar's unambiguous range and velocity). ``outputs`` (a
    :class:`waveman.ros2.outputs.Outputs`, ``--ros2`` / ``--record``) gets every frame with its
    ground truth and every decision, as in ``waveman serve``; its owner closes it.
    """

    def __init__(self, source_factory: Callable[[], Any], segmenter_factory: Callable[[], Any],
                 recogniser_factory: Callable[[], Any] | None = None, features: FeatureView | None = None,
                 sender: Any = None, robot_state: Callable[[], dict] | None = None,
                 radar: RadarConfig | None = None, radar_record: dict | None = None,
                 record_dir: str | Path = ".", title: str = "",
                 radar_height_m: float | None = None, allowed_hosts: tuple[str, ...] = LOOPBACK_NAMES,
                 trail_frames: int = TRAIL_FRAMES, range_doppler: RangeDopplerConfig | None = None,
                 outputs: Any = None):
        if not isinstance(trail_frames, int) or isinstance(trail_frames, bool) \
                or not 0 <= trail_frames <= MAX_TRAIL_FRAMES:
            raise ValueError(f"trail_frames: must be an integer in 0..{MAX_TRAIL_FRAMES}, got {trail_frames!r}")
        self.trail_frames = trail_frames
        self.outputs = outputs
        self.source_factory = source_factory
        self.allowed_hosts = tuple(allowed_hosts)
        self.segmenter_factory = segmenter_factory
        self.recogniser_factory = recogniser_factory
        self.features = features
        self.sender = sender
        self.heartbeat = None
        self.robot_state = robot_state
        self.robot_link = RobotLink()
        self.radar = radar or RadarConfig()
        self.range_doppler = range_doppler or RangeDopplerConfig.for_radar(self.radar)
        #: the radar_config written into recorded files (the source's, as complete as it is known)
        self.radar_record = radar_record if radar_record is not None else self.radar.to_dict()
        self.record_dir = Path(record_dir)
        self.title = title
        self.radar_height_m = radar_height_m
        self.hub = Hub()
        self.session: CollectionSession | None = None
        self.runner: SourceRunner | None = None
        self.processor: LiveProcessor | None = None
        self.source_ended = False
        self.source_error: str | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._session_lock = threading.Lock()
        self._background: set[asyncio.Task] = set()
        self.app = self._build_app()

    # -- thread -> loop ----------------------------------------------------------------
    def emit(self, channel: str, message: dict) -> None:
        """Publish from any thread (JSON is encoded here, off the event loop)."""
        text = dumps(message)
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        try:
            loop.call_soon_threadsafe(self.hub.publish, channel, text)
        except RuntimeError:  # loop closing during shutdown
            pass

    def _on_frame_record(self, frame) -> None:
        session = self.session
        if session is not None and not session.done:
            session.push(frame)

    def _hold_commands(self) -> str | None:
        # a person recording twenty waves does not want the robot to greet twenty times
        session = self.session
        return "recording" if session is not None and not session.done else None

    def _on_source_end(self, error: BaseException | None) -> None:
        self.source_ended = True
        self.source_error = None if error is None else f"{type(error).__name__}: {error}"
        self.emit("status", self.status_message())

    def status_message(self) -> dict:
        return {"type": "status", "title": self.title, "source_ended": self.source_ended,
                "source_error": self.source_error, "model": self.recogniser_factory is not None,
                "robot": self.robot_state is not None, "sending": self.sender is not None}

    def link_message(self) -> dict:
        """The radar and robot links, as the page's header shows them."""
        runner = self.runner
        age = None if runner is None or runner.last_frame_at is None else time.monotonic() - runner.last_frame_at
        radar = radar_link(runner.source if runner else None, runner.frames if runner else 0, age,
                           self.source_ended, self.source_error, self.radar.frame_period_s)
        if self.robot_state is not None:
            robot = self.robot_link.status()
        elif self.sender is not None:  # UDP only: nothing answers, so nothing says the robot is up
            host, port = self.sender.target
            robot = {"state": "unknown", "detail": f"sending to {host}:{port}, no --robot state link"}
        else:
            robot = {"state": "none", "detail": "no robot"}
        return {"type": "link", "radar": radar, "robot": robot}

    # -- lifecycle ----------------------------------------------------------------------
    async def _start(self) -> None:
        self._loop = asyncio.get_running_loop()
        recogniser = self.recogniser_factory() if self.recogniser_factory is not None else None
        lock = threading.Lock()
        self.processor = LiveProcessor(self.emit, recogniser, None if recogniser else self.segmenter_factory(),
                                       self.features, sender=self.sender, sender_lock=lock,
                                       hold_commands=self._hold_commands,
                                       range_doppler=RangeDopplerMap(self.range_doppler), outputs=self.outputs)
        listeners = [self.processor.push, self._on_frame_record]
        if self.sender is not None:
            self.heartbeat = Heartbeat(self.sender, lock=lock).start()
            listeners.append(lambda frame: self.heartbeat.progress())
        source = self.source_factory()
        self.runner = SourceRunner(source, listeners, on_end=self._on_source_end,
                                   truth_listeners=[self.outputs.frame] if self.outputs is not None else ())
        self.emit("status", self.status_message())
        self.runner.start()
        if self.robot_state is not None:
            self._spawn(self._poll_robot())
        self._spawn(self._publish_links())

    async def _stop(self) -> None:
        if self.runner is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.runner.stop)
        if self.heartbeat is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.heartbeat.stop)
        for task in list(self._background):
            task.cancel()
        await asyncio.gather(*self._background, return_exceptions=True)
        self._loop = None

    def _spawn(self, coro) -> asyncio.Task:
        task = asyncio.get_running_loop().create_task(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)
        return task

    async def _poll_robot(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            try:
                state = await loop.run_in_executor(None, self.robot_state)
                msg = {"type": "robot", "ok": True, "state": state}
                self.robot_link.polled()
            except Exception as exc:  # robot down or not answering: shown on the page, not fatal
                msg = {"type": "robot", "ok": False, "error": f"{type(exc).__name__}: {exc}"}
                self.robot_link.polled(msg["error"])
            self.hub.publish("robot", dumps(msg))
            await asyncio.sleep(ROBOT_POLL_S)

    async def _publish_links(self) -> None:
        while True:
            self.hub.publish("link", dumps(self.link_message()))
            await asyncio.sleep(LINK_PERIOD_S)

    # -- the app ----------------------------------------------------------------------
    def _build_app(self) -> FastAPI:
        @contextlib.asynccontextmanager
        async def lifespan(app):
            await self._start()
            try:
                yield
            finally:
                await self._stop()

        app = FastAPI(title="WaveMan dashboard", lifespan=lifespan, docs_url=None, redoc_url=None,
                      openapi_url=None)
        # Only requests addressed to this computer by name (no DNS rebinding of a web page onto it)
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=list(self.allowed_hosts))
        app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

        @app.get("/")
        async def index():
            return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-store"})

        @app.get("/favicon.ico")
        async def favicon():
            return FileResponse(STATIC_DIR / "favicon.svg", media_type="image/svg+xml")

        @app.get("/api/layout")
        async def layout():
            return {**room_layout(self.radar, self.radar_height_m), "trail_frames": self.trail_frames,
                    "range_doppler": self.range_doppler.to_dict()}

        @app.get("/api/status")
        async def status():
            return {**self.status_message(), **self.hub.stats(), "tasks": len(asyncio.all_tasks()),
                    "frames": self.runner.frames if self.runner else 0,
                    "decisions": self.processor.decisions if self.processor else 0,
                    "link": {k: v for k, v in self.link_message().items() if k != "type"}}

        @app.get("/api/record")
        async def record_status():
            return self.session.status() if self.session else {"type": "record", "state": "idle"}

        @app.post("/api/record/start")
        async def record_start(request: Request):
            _same_origin(request)
            try:
                body = await request.json()
            except ValueError:
                raise HTTPException(400, "record: the body must be a JSON object") from None
            if not isinstance(body, dict):
                raise HTTPException(400, "record: the body must be a JSON object")
            name = str(body.get("out", ""))
            if not _SAFE_NAME.match(name):
                raise HTTPException(400, f"out: {name!r} must be a plain file name ending in .h5 "
                                         f"(saved in {self.record_dir})")
            body["out"] = self.record_dir / name
            try:
                plan = CollectionPlan.from_dict(body)
                check_output(plan.out, self.radar_record)
            except (TypeError, ValueError) as exc:
                raise HTTPException(400, str(exc)) from None
            with self._session_lock:
                if self.session is not None and not self.session.done:
                    raise HTTPException(409, "a recording is already running; stop it first")
                self.session = CollectionSession(plan, self.segmenter_factory(), radar_config=self.radar_record,
                                                 on_change=lambda s: self.emit("record", s))
            status = self.session.status()
            self.emit("record", status)
            return status

        def _act(name: str):
            session = self.session
            if session is None:
                raise HTTPException(409, f"{name}: no recording")
            try:
                getattr(session, name)()
            except RuntimeError as exc:
                raise HTTPException(409, str(exc)) from None
            except OSError as exc:
                raise HTTPException(500, str(exc)) from None
            return session.status()

        @app.post("/api/record/accept")
        async def record_accept(request: Request):
            _same_origin(request)
            return await asyncio.get_running_loop().run_in_executor(None, _act, "accept")

        @app.post("/api/record/redo")
        async def record_redo(request: Request):
            _same_origin(request)
            return _act("redo")

        @app.post("/api/record/stop")
        async def record_stop(request: Request):
            _same_origin(request)
            return _act("stop")

        @app.websocket("/ws")
        async def live(websocket: WebSocket):
            if not _origin_ok(websocket.headers):  # another site's page may not read the radar
                await websocket.close(code=1008)
                return
            await websocket.accept()
            slot = self.hub.connect()
            sender = asyncio.create_task(self._send(websocket, slot))
            try:
                while True:  # the page sends nothing we need; this notices the close
                    msg = await websocket.receive()
                    if msg["type"] == "websocket.disconnect":
                        break
            except (WebSocketDisconnect, RuntimeError):
                pass
            finally:
                self.hub.disconnect(slot)
                sender.cancel()
                await asyncio.gather(sender, return_exceptions=True)

        return app

    @staticmethod
    async def _send(websocket: WebSocket, slot: ClientSlot) -> None:
        try:
            while True:
                for text in await slot.take():
                    await websocket.send_text(text)
        except asyncio.CancelledError:
            raise
        except Exception:  # the client went away mid-send; the receive side ends the handler
            return


def _origin_ok(headers) -> bool:
    """A browser request from this page: its Origin (when sent) names the host it was sent to."""
    origin = headers.get("origin")
    if origin is None:  # not a browser page (curl, tests, the CLI)
        return True
    host = headers.get("host", "")
    return origin in (f"http://{host}", f"https://{host}")


def _same_origin(request: Request) -> None:
    """Commands must come from this page as JSON: a form on another site cannot send them."""
    if not _origin_ok(request.headers):
        raise HTTPException(403, "cross-origin request refused")
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
        raise HTTPException(415, "send the body as application/json")


def make_server(dashboard: Dashboard, host: str = "127.0.0.1", port: int = 8000, log_level: str = "warning"):
    """A uvicorn server for the dashboard (``.run()`` blocks; tests run it in a thread)."""
    import uvicorn

    config = uvicorn.Config(dashboard.app, host=host, port=port, log_level=log_level, ws="websockets-sansio",
                            lifespan="on", timeout_graceful_shutdown=3)
    return uvicorn.Server(config)

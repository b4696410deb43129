"""The labelling server: a Flask app that serves each human teacher's queries to the holder of that teacher's token.

Every request carries the token (``?token=`` or the ``X-Labelling-Token`` header); a request without a valid one is
refused (403) before anything else runs, and a token reaches only its own teacher's queries. Endpoints:

Each page (browser tab) also sends its own id, ``?tab=`` (letters, digits, ``-`` and ``_``): leases, delivered
clips and undo are per tab. Endpoints:

- ``GET /``: the labelling page
- ``GET /api/task``: what the labeller judges (task, legend of the picture, objectives), from the env's config
- ``GET /api/progress[?query_id=]``: labels given, skips, queries waiting, labels left, seconds per answer; renews the
  tab's lease of the query it shows
- ``GET /api/next``: lease the next query (``{"query": null}`` when none waits)
- ``GET /api/queries/<id>``: a query and the state of its clips (``ready``, ``queued``, ``rendering``, ``failed``)
- ``GET /api/clips/<id>/<side>``: the WebM clip of side ``0`` (left) or ``1`` (right); 202 while it is rendered
- ``POST /api/shown`` ``{"query_id": int}``: the page has both clips loaded (after both were delivered to it): the
  minimum viewing time starts
- ``POST /api/answer`` ``{"query_id": int, "label": 0 | 0.5 | 1 | "skip", "time_to_answer_s": float?}``: stored
  durably before the reply; a label counts only from the tab that holds the lease, reported the clips shown, and
  watched them ``min_view_s``; a skip needs the lease only (a clip that failed can be skipped)
- ``POST /api/undo``: take back this tab's last answer
- ``POST /api/release`` ``{"query_id": int}``: give a shown query back to the queue

Bad requests get a 4xx with ``{"error": "..."}`` and write nothing: 400 (malformed or too deeply nested body, label
outside {0, 0.5, 1, skip}), 403 (token), 404 (unknown query id), 409 (an answer replayed, nothing to undo; with
``"reason"``: ``"stale"`` when another tab holds the query, ``"not_shown"``, ``"too_soon"``), 413 (a body over
``MAX_BODY_BYTES``, refused before it is read).
"""

from __future__ import annotations

import hmac
import json
import math
import re
import threading
from importlib import resources
from typing import Any

from flask import Flask, Response, g, jsonify, request, send_file
from werkzeug.exceptions import HTTPException
from werkzeug.serving import WSGIRequestHandler, make_server

from sb3_lemur.human.clips import ClipRenderer
from sb3_lemur.human.teacher import SKIP, HumanTeacher, Query, QueryError

TOKEN_HEADER = "X-Labelling-Token"
MAX_BODY_BYTES = 16 * 1024  # every request body is a small JSON object
TAB_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")


class QuietRequestHandler(WSGIRequestHandler):
    """Werkzeug's handler without its access log (whose lines would hold the tokens)."""

    def log_request(self, code: int | str = "-", size: int | str = "-") -> None:
        pass


class BadRequest(QueryError):
    status = 400


def _json_body(allowed: set[str], required: set[str]) -> dict[str, Any]:
    try:
        body = json.loads(request.get_data(cache=False, as_text=False) or b"null")
    except (ValueError, RecursionError):  # RecursionError: a deeply nested body
        raise BadRequest("the body must be a JSON object") from None
    if not isinstance(body, dict):
        raise BadRequest("the body must be a JSON object")
    unknown = sorted(set(body) - allowed)
    if unknown:
        raise BadRequest(f"unknown field {unknown[0]!r}: allowed fields are {', '.join(sorted(allowed))}")
    missing = sorted(required - set(body))
    if missing:
        raise BadRequest(f"missing field {missing[0]!r}")
    return body


def _query_id(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise BadRequest(f"query_id must be an integer, got {value!r}")
    return value


def _tab() -> str | None:
    tab = request.args.get("tab")
    if tab is None:
        return None
    if not TAB_ID.fullmatch(tab):
        raise BadRequest("tab must be 1 to 64 letters, digits, '-' or '_'")
    return tab


def create_app(
    teachers: list[HumanTeacher], renderer: ClipRenderer | None = None, task: dict[str, Any] | None = None,
    show_model: bool = False,
) -> Flask:  # fmt: skip
    """The labelling app for some human teachers (one token each).

    :param teachers: the human teachers it serves
    :param renderer: renders their clips; None serves queries without clips (``clips: "unavailable"``: nothing can be
        shown, so only skips are accepted)
    :param task: what the page tells the labeller (``title``, ``description``, ``legend``, ``objectives``)
    :param show_model: also show the weight a query was asked at and the fitted model's prediction (off by default:
        both invite the labeller to anchor on them)
    """
    app = Flask(__name__, static_folder=None)
    app.config["MAX_CONTENT_LENGTH"] = MAX_BODY_BYTES
    page = resources.files("sb3_lemur.human").joinpath("static/index.html").read_text(encoding="utf-8")

    @app.before_request
    def check_token() -> Any:
        token = request.args.get("token") or request.headers.get(TOKEN_HEADER) or ""
        for teacher in teachers:
            if hmac.compare_digest(token.encode(), teacher.token.encode()):
                g.teacher = teacher
                return None
        return jsonify(error="missing or wrong token: open the URL the training run printed"), 403

    @app.errorhandler(QueryError)
    def query_error(error: QueryError) -> Any:
        reason = getattr(error, "reason", None)
        return jsonify(error=str(error), **({} if reason is None else {"reason": reason})), error.status

    @app.errorhandler(HTTPException)
    def http_error(error: HTTPException) -> Any:
        return jsonify(error=error.description), error.code

    def clip_status(teacher: HumanTeacher, query: Query) -> str:
        return "unavailable" if renderer is None else renderer.status(teacher, query)

    def describe(teacher: HumanTeacher, query: Query) -> dict[str, Any]:
        return {
            "id": query.query_id,
            "state": query.state,
            "step": query.step,
            "clips": clip_status(teacher, query),
            "clip_error": None if renderer is None else renderer.error(teacher, query.query_id),
            "weight_asked": None if query.weight is None or not show_model else [float(w) for w in query.weight],
            "prediction": query.prediction if show_model else None,
            "min_view_s": teacher.min_view_s,
            "padded": [bool(mask is not None and mask.any()) for mask in (query.mask("0"), query.mask("1"))],
        }

    @app.get("/")
    def index() -> Response:
        return Response(page, mimetype="text/html")

    @app.get("/api/task")
    def task_info() -> Any:
        return jsonify(task or {})

    @app.get("/api/progress")
    def progress() -> Any:
        teacher: HumanTeacher = g.teacher
        tab = _tab()
        query_id = request.args.get("query_id", type=int)
        holds = None if query_id is None or tab is None else teacher.renew(query_id, tab)
        return jsonify({**teacher.progress(), "holds_query": holds})

    @app.get("/api/next")
    def next_query() -> Any:
        teacher: HumanTeacher = g.teacher
        query = teacher.next_query(_tab())
        return jsonify(query=None if query is None else describe(teacher, query), progress=teacher.progress())

    @app.get("/api/queries/<int:query_id>")
    def show_query(query_id: int) -> Any:
        teacher: HumanTeacher = g.teacher
        return jsonify(describe(teacher, teacher.query(query_id)))

    @app.get("/api/clips/<int:query_id>/<side>")
    def clip(query_id: int, side: str) -> Any:
        teacher: HumanTeacher = g.teacher
        if side not in ("0", "1"):
            raise BadRequest(f"side must be 0 (left) or 1 (right), got {side!r}")
        query = teacher.query(query_id)
        state = clip_status(teacher, query)
        if state == "unavailable":
            return jsonify(error="this server renders no clips"), 404
        if state == "failed":
            return jsonify(error=f"rendering failed: {renderer.error(teacher, query_id)}"), 500  # type: ignore[union-attr]  # the renderer exists whenever a teacher has clips to serve
        if state != "ready":
            return jsonify(status=state), 202, {"Retry-After": "1"}
        path = renderer.path(teacher, query_id, side).absolute()  # type: ignore[union-attr]  # the renderer exists whenever a teacher has clips to serve
        response = send_file(path, mimetype="video/webm")
        response.headers["Cache-Control"] = "no-store"  # each showing fetches its clips: that is how a showing is known
        teacher.clip_sent(query_id, side, _tab())
        return response

    @app.post("/api/shown")
    def shown() -> Any:
        teacher: HumanTeacher = g.teacher
        body = _json_body({"query_id"}, {"query_id"})
        return jsonify(min_view_s=teacher.mark_shown(_query_id(body["query_id"]), _tab()))

    @app.post("/api/answer")
    def answer() -> Any:
        teacher: HumanTeacher = g.teacher
        body = _json_body({"query_id", "label", "time_to_answer_s"}, {"query_id", "label"})
        query_id = _query_id(body["query_id"])
        label = body["label"]
        if label != SKIP and (isinstance(label, bool) or not isinstance(label, int | float)):
            raise BadRequest(f"label must be 0, 0.5, 1 or 'skip', got {label!r}")
        elapsed = body.get("time_to_answer_s")
        if elapsed is not None and (
            isinstance(elapsed, bool) or not isinstance(elapsed, int | float) or not math.isfinite(elapsed) or elapsed < 0
        ):
            raise BadRequest(f"time_to_answer_s must be a non-negative number of seconds, got {elapsed!r}")
        event = teacher.answer(query_id, label, elapsed, tab=_tab(), require_shown=True)
        return jsonify(event=event, progress=teacher.progress())

    @app.post("/api/undo")
    def undo() -> Any:
        teacher: HumanTeacher = g.teacher
        return jsonify(query_id=teacher.undo(_tab(), only_own=True), progress=teacher.progress())

    @app.post("/api/release")
    def release() -> Any:
        teacher: HumanTeacher = g.teacher
        body = _json_body({"query_id"}, {"query_id"})
        teacher.release(_query_id(body["query_id"]), _tab())
        return jsonify(released=body["query_id"])

    return app


class LabellingServer:
    """The labelling app served from a background thread of the training process.

    :param teachers: the human teachers
    :param renderer: their clip renderer (started and stopped with the server)
    :param host: interface to bind; ``127.0.0.1`` (the default) keeps the page on this machine
    :param port: TCP port; 0 picks a free one
    :param task: what the page tells the labeller (see :func:`create_app`)
    :param show_model: show the asked weight and the model's prediction (see :func:`create_app`)
    """

    def __init__(
        self, teachers: list[HumanTeacher], renderer: ClipRenderer | None = None, host: str = "127.0.0.1", port: int = 0,
        task: dict[str, Any] | None = None, show_model: bool = False,
    ):  # fmt: skip
        self.teachers = teachers
        self.renderer = renderer
        self.host = host
        self.app = create_app(teachers, renderer, task, show_model)
        self._server = make_server(host, port, self.app, threaded=True, request_handler=QuietRequestHandler)
        self.port = int(self._server.server_port)
        self._thread: threading.Thread | None = None

    def url(self, teacher: HumanTeacher) -> str:
        """The page's address for one teacher, token included."""
        return f"http://{self.host}:{self.port}/?token={teacher.token}"

    @property
    def urls(self) -> dict[str, str]:
        """Teacher name -> the address of their labelling page."""
        return {teacher.name: self.url(teacher) for teacher in self.teachers}

    def start(self) -> LabellingServer:
        """Serve (and render clips) in daemon threads."""
        if self.renderer is not None:
            for teacher in self.teachers:
                self.renderer.watch(teacher)
            self.renderer.start()
        self._thread = threading.Thread(target=self._server.serve_forever, name="lemur-labelling-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and rendering; an answer being stored when it is called is stored in full first."""
        self._server.shutdown()
        self._server.server_close()
        for teacher in self.teachers:
            with teacher.lock:  # a request thread appends its label under this lock
                pass
        if self._thread is not None:
            self._thread.join(5)
        if self.renderer is not None:
            self.renderer.stop()

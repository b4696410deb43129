"""Serving a run's labelling page: the clip renderer and the Flask server of its human teachers, started on demand.

The page's address survives a resume: the port and each teacher's token are kept in ``labelling.json`` in the run
folder (owner-only permissions, 0600) and reused, so a tab left open reconnects by itself to the resumed run.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path
from typing import Any

from sb3_lemur.human.teacher import HumanTeacher

ADDRESS_FILE = "labelling.json"


def read_address(run_dir: str | os.PathLike) -> dict[str, Any]:
    """The port and tokens a run served its page with (empty when it never did or the file is unreadable).

    :param run_dir: the run folder
    """
    path = Path(run_dir) / ADDRESS_FILE
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(saved, dict):
        return {}
    port = saved.get("port")
    tokens = saved.get("tokens")
    return {
        "port": port if isinstance(port, int) and 0 < port <= 65535 else None,
        "tokens": {k: v for k, v in tokens.items() if isinstance(v, str) and v} if isinstance(tokens, dict) else {},
    }


def write_address(run_dir: str | os.PathLike, port: int, tokens: dict[str, str]) -> Path:
    """Keep the port and tokens in ``labelling.json``, readable and writable by the owner only.

    :param run_dir: the run folder
    :param port: the port served on
    :param tokens: teacher name -> token
    """
    path = Path(run_dir) / ADDRESS_FILE
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, stat.S_IRUSR | stat.S_IWUSR)
    try:
        os.fchmod(fd, stat.S_IRUSR | stat.S_IWUSR)  # also when the file existed with wider permissions
        os.write(fd, (json.dumps({"port": port, "tokens": tokens}, indent=2) + "\n").encode("utf-8"))
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return path


def serve_labelling(
    humans: list[HumanTeacher], env_id: str, config: Any, host: str | None = None, port: int | None = None,
    quiet: bool = False, run_dir: str | os.PathLike | None = None,
) -> Any:  # fmt: skip
    """Start the labelling server of ``humans`` (clips rendered from ``env_id``) and print each teacher's URL.

    :param humans: the run's human teachers
    :param env_id: the env whose frames the clips show
    :param config: the run's configuration (``human`` section, ``env_kwargs``)
    :param host: interface to bind (default: the config's ``human.host``)
    :param port: TCP port (default: the config's ``human.port``; 0 reuses the run's saved port, else picks a free one)
    :param quiet: do not print the URLs
    :param run_dir: the run folder, where the port and tokens are kept (None: a fresh address each time)
    :return: the started :class:`~sb3_lemur.human.server.LabellingServer`
    """
    from sb3_lemur.human.clips import ClipRenderer, EnvMaker
    from sb3_lemur.human.server import LabellingServer
    from sb3_lemur.human.tasks import task_for

    settings = config.human
    env_kwargs = dict(config.env_kwargs)
    saved = read_address(run_dir) if run_dir is not None else {}
    for teacher in humans:
        token = saved.get("tokens", {}).get(teacher.name)
        if token is not None:
            teacher.token = token
    wanted = settings.port if port is None else port
    candidates = [wanted] if wanted else ([saved["port"]] if saved.get("port") else []) + [0]
    renderer = ClipRenderer(
        EnvMaker(env_id, env_kwargs), settings.fps, settings.frame_size, settings.render_ahead,
        in_process=not settings.render_process, shadows=settings.shadows, reflections=settings.reflections,
        frame_stride=settings.frame_stride, overlay=settings.overlay,
    )  # fmt: skip
    bind = settings.host if host is None else host
    task = task_for(env_id, settings)
    server = None
    for i, candidate in enumerate(candidates):
        try:
            server = LabellingServer(humans, renderer, bind, candidate, task=task, show_model=settings.show_model)
            break
        except OSError as error:
            if i == len(candidates) - 1:
                raise
            if not quiet:
                print(f"the run's labelling port {candidate} is taken ({error}): serving on a new port", flush=True)
    assert server is not None
    server.start()
    if run_dir is not None:
        write_address(run_dir, server.port, {t.name: t.token for t in humans})
    if not quiet:
        for name, url in server.urls.items():
            print(f"labelling page for teacher {name}: {url}", flush=True)
    return server


__all__ = ["ADDRESS_FILE", "read_address", "serve_labelling", "write_address"]

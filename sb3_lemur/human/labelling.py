"""Serving a run's labelling page: the clip renderer and the Flask server of its human teachers, started on demand."""

from __future__ import annotations

from typing import Any

from sb3_lemur.env_util import make_mo_env
from sb3_lemur.human.teacher import HumanTeacher


def serve_labelling(
    humans: list[HumanTeacher], env_id: str, config: Any, host: str | None = None, port: int | None = None,
    quiet: bool = False,
) -> Any:  # fmt: skip
    """Start the labelling server of ``humans`` (clips rendered from ``env_id``) and print each teacher's URL.

    :param humans: the run's human teachers
    :param env_id: the env whose frames the clips show
    :param config: the run's configuration (``human`` section, ``env_kwargs``)
    :param host: interface to bind (default: the config's ``human.host``)
    :param port: TCP port (default: the config's ``human.port``; 0 picks a free one)
    :param quiet: do not print the URLs
    :return: the started :class:`~sb3_lemur.human.server.LabellingServer`
    """
    from sb3_lemur.human.clips import ClipRenderer
    from sb3_lemur.human.server import LabellingServer

    settings = config.human
    env_kwargs = dict(config.env_kwargs)
    renderer = ClipRenderer(
        lambda: make_mo_env(env_id, render_mode="rgb_array", **env_kwargs), settings.fps, settings.frame_size
    )
    server = LabellingServer(
        humans, renderer, settings.host if host is None else host, settings.port if port is None else port
    ).start()
    if not quiet:
        for name, url in server.urls.items():
            print(f"labelling page for teacher {name}: {url}", flush=True)
    return server


__all__ = ["serve_labelling"]

"""The ``human:`` section of a run's config: where the labelling page is served and when human labels refit a model."""

from __future__ import annotations

from sb3_lemur.sections import section


@section("human")
class HumanConfig:
    """Settings of the human teachers of a run (see :mod:`sb3_lemur.human`).

    :param host: interface the labelling server binds to; ``127.0.0.1`` keeps it on this machine (``--host 0.0.0.0``
        exposes it on purpose)
    :param port: TCP port; 0 reuses the run's port (kept in ``labelling.json`` in the run folder, with the tokens, so
        that a resumed run has the same URLs) or, the first time or when that port is taken, picks a free one
    :param refit_labels: refit a human teacher's reward model, between MORL turns, once this many new labels arrived
        since its last fit
    :param lease_timeout_s: a query shown but not answered goes back to the queue after this many seconds
    :param min_view_s: seconds both clips must have been on screen before an answer counts
    :param show_model: show the labeller the weight a query was asked at and the fitted model's prediction (off by
        default: both invite anchoring on them)
    :param task: what the labeller is asked to judge (default: the env's text in :mod:`sb3_lemur.human.tasks`)
    :param legend: what the picture shows (default: the env's text in :mod:`sb3_lemur.human.tasks`)
    :param render_ahead: queries per human teacher whose clips are drawn ahead of the labeller (the rest wait their turn)
    :param render_process: draw clips in a separate process (True), so that drawing MuJoCo frames does not slow
        training down, or in a thread of the training process
    :param fps: frames per second of the rendered clips
    :param frame_size: height and width in pixels of the rendered clips (a multiple of 16)
    :param frame_stride: draw every ``frame_stride``-th step of a segment (1: every step; the clip plays at
        ``fps / frame_stride`` so that it lasts as long as the segment)
    :param shadows: draw MuJoCo's shadows (off: on a machine without a GPU they cost most of each frame; the body, the
        tracking camera and the floor are drawn either way)
    :param reflections: draw MuJoCo's floor reflections
    :param overlay: write the distance run and the forward speed on the frames of envs whose body runs along x
        (MuJoCo locomotion: MO-HalfCheetah, MO-Hopper)
    """

    host: str = "127.0.0.1"
    port: int = 0
    refit_labels: int = 10
    lease_timeout_s: float = 300.0
    min_view_s: float = 1.0
    show_model: bool = False
    task: str = ""
    legend: str = ""
    render_ahead: int = 8
    render_process: bool = True
    fps: int = 15
    frame_size: int = 256
    frame_stride: int = 1
    shadows: bool = False
    reflections: bool = False
    overlay: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.port, int) or not 0 <= self.port <= 65535:
            raise ValueError(f"port must be an integer in [0, 65535] (0 picks a free one), got {self.port!r}")
        if not isinstance(self.refit_labels, int) or self.refit_labels < 1:
            raise ValueError(f"refit_labels must be a positive integer, got {self.refit_labels!r}")
        if not self.lease_timeout_s > 0:
            raise ValueError(f"lease_timeout_s must be > 0 seconds, got {self.lease_timeout_s!r}")
        if isinstance(self.min_view_s, bool) or not isinstance(self.min_view_s, int | float) or not self.min_view_s >= 0:
            raise ValueError(f"min_view_s must be a number of seconds >= 0, got {self.min_view_s!r}")
        if not isinstance(self.show_model, bool):
            raise ValueError(f"show_model must be true or false, got {self.show_model!r}")
        for key in ("task", "legend"):
            if not isinstance(getattr(self, key), str):
                raise ValueError(f"{key} must be a string, got {getattr(self, key)!r}")
        if not isinstance(self.render_ahead, int) or self.render_ahead < 1:
            raise ValueError(f"render_ahead must be a positive integer, got {self.render_ahead!r}")
        if not isinstance(self.render_process, bool):
            raise ValueError(f"render_process must be true or false, got {self.render_process!r}")
        if not isinstance(self.fps, int) or self.fps < 1:
            raise ValueError(f"fps must be a positive integer, got {self.fps!r}")
        if not isinstance(self.frame_size, int) or self.frame_size < 16 or self.frame_size % 16:
            raise ValueError(f"frame_size must be a multiple of 16 pixels (>= 16), got {self.frame_size!r}")
        if isinstance(self.frame_stride, bool) or not isinstance(self.frame_stride, int) or self.frame_stride < 1:
            raise ValueError(f"frame_stride must be a positive integer (1 draws every step), got {self.frame_stride!r}")
        for key in ("shadows", "reflections", "overlay"):
            if not isinstance(getattr(self, key), bool):
                raise ValueError(f"{key} must be true or false, got {getattr(self, key)!r}")

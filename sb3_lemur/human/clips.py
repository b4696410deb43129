"""Segments rendered to video clips from the env's ``rgb_array`` frames, off the training hot path (a worker thread, or
a separate renderer process), a bounded number of queries ahead of the labeller.

A segment holds observations, not simulator states, so a frame is drawn by putting the env in the state an observation
describes (a *state setter*, per env class) and calling ``render()``. Shipped setters: the shipped
``TwoGoalPointEnv`` and every Gymnasium MuJoCo env (``MujocoEnv.set_state`` from ``qpos``/``qvel`` read off the
observation). The root's x, which locomotion envs leave out of their observations, is integrated from the observed x
velocity, and the env's ``track`` camera follows the body: the body moves over the floor as it did, so that forward
speed can be judged. Register others with
:func:`register_state_setter`. MuJoCo renders headless with ``MUJOCO_GL=egl`` (a GPU or Mesa's EGL) or
``MUJOCO_GL=osmesa`` (Debian's ``libosmesa6``).

Clips are WebM (VP8, encoded by the ffmpeg that the ``imageio-ffmpeg`` wheel ships), one per side of a query, cached in
``<dataset directory>/clips/``. Steps after the end of an episode (a segment's padding mask) are shown as an
"episode over" card.
"""

from __future__ import annotations

import collections
import os
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sb3_lemur.human.teacher import HumanTeacher, Query

StateSetter = Callable[[Any, np.ndarray], None]
STATE_SETTERS: dict[type, StateSetter] = {}
CLIP_SUFFIX = ".webm"


def register_state_setter(env_class: type, setter: StateSetter) -> None:
    """Teach the renderer to draw an env class from an observation.

    :param env_class: the class of ``env.unwrapped`` (subclasses match too)
    :param setter: ``setter(unwrapped_env, observation)`` puts the env in the state the observation describes
    """
    STATE_SETTERS[env_class] = setter


def _set_two_goal_point(env: Any, observation: np.ndarray) -> None:
    env.set_position(observation[:2])


def _set_mujoco(env: Any, observation: np.ndarray) -> None:
    nq, nv = env.model.nq, env.model.nv
    obs = np.asarray(observation, dtype=np.float64)
    if len(obs) <= nq + nv:
        skipped = nq + nv - len(obs)  # positions left out of the observation (x of HalfCheetah, x and y of Swimmer)
    else:  # the observation also holds contact forces etc. after qpos and qvel (Ant, Humanoid)
        skipped = 2 if getattr(env, "_exclude_current_positions_from_observation", False) else 0
    qpos = np.array(env.init_qpos, dtype=np.float64)
    qpos[skipped:] = obs[: nq - skipped]
    env.set_state(qpos, obs[nq - skipped : nq - skipped + nv])


def _observes_no_root_x(env: Any) -> bool:
    """Whether a MuJoCo env's observations leave out the root's x position (HalfCheetah, Hopper, Walker2d, Swimmer)."""
    model = getattr(env, "model", None)
    if model is None or not hasattr(env, "_get_obs"):
        return False
    return bool(getattr(env, "_exclude_current_positions_from_observation", False))


def use_tracking_camera(env: Any) -> bool:
    """Draw a MuJoCo env through its ``track`` camera (it follows the body, the floor moves past it) when it has one
    and no camera was chosen: with the default free camera a running cheetah leaves the picture.

    :return: whether the tracking camera is used
    """
    unwrapped = getattr(env, "unwrapped", env)
    renderer = getattr(unwrapped, "mujoco_renderer", None)
    model = getattr(unwrapped, "model", None)
    if renderer is None or model is None or getattr(renderer, "camera_id", None) not in (None, -1):
        return False
    names = [model.camera(i).name for i in range(model.ncam)]
    if "track" not in names:
        return False
    renderer.camera_id = names.index("track")
    return True


def set_mujoco_view(env: Any, frame_size: int, shadows: bool = False, reflections: bool = False) -> bool:
    """Draw a MuJoCo env at the clip's size, with or without shadows and floor reflections.

    Mesa's software GL (``MUJOCO_GL=osmesa``, a machine without a GPU) spends most of a frame on the shadow map; without
    shadows and reflections the body, the tracking camera and the checkered floor (what shows speed) are all still
    drawn. Frames are drawn at ``frame_size`` instead of the env's default size and then shrunk.

    :param env: a MuJoCo env made with ``render_mode="rgb_array"``, before its first ``render()``
    :param frame_size: the clip's height and width in pixels
    :param shadows: keep the lights' shadows
    :param reflections: keep the floor's reflections
    :return: whether the env is a MuJoCo env (others are left alone)
    """
    unwrapped = getattr(env, "unwrapped", env)
    renderer = getattr(unwrapped, "mujoco_renderer", None)
    model = getattr(unwrapped, "model", None)
    if renderer is None or model is None or not hasattr(model, "light_castshadow"):
        return False
    no_viewer_yet = not getattr(renderer, "_viewers", None)
    if no_viewer_yet and frame_size <= min(model.vis.global_.offwidth, model.vis.global_.offheight):
        renderer.width = renderer.height = int(frame_size)  # the off-screen viewer is made at the first render()
    if not shadows:
        model.light_castshadow[:] = 0
    if not reflections:
        model.mat_reflectance[:] = 0.0
    return True


def _register_defaults() -> None:
    from sb3_lemur.envs.two_goal_point import TwoGoalPointEnv

    register_state_setter(TwoGoalPointEnv, _set_two_goal_point)
    try:
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
    except ImportError:  # pragma: no cover - mujoco is a dependency
        return
    register_state_setter(MujocoEnv, _set_mujoco)


def state_setter_for(env: Any) -> StateSetter:
    """The registered setter of an env's unwrapped class.

    :raises ValueError: when none is registered
    """
    if not STATE_SETTERS:
        _register_defaults()
    for cls in type(env.unwrapped).__mro__:
        if cls in STATE_SETTERS:
            return STATE_SETTERS[cls]
    raise ValueError(
        f"no state setter for {type(env.unwrapped).__name__}: the labelling page cannot draw it from observations; "
        "register one with sb3_lemur.human.clips.register_state_setter(EnvClass, setter)"
    )


def _fit(frame: np.ndarray, size: int) -> np.ndarray:
    from PIL import Image

    if frame.shape[:2] == (size, size) and frame.shape[-1] == 3:
        return np.ascontiguousarray(frame, dtype=np.uint8)
    image = Image.fromarray(np.ascontiguousarray(frame[..., :3], dtype=np.uint8))
    resample = Image.Resampling.NEAREST if max(image.size) < size else Image.Resampling.BILINEAR
    return np.asarray(image.resize((size, size), resample))


def draw_motion_overlay(frame: np.ndarray, distance: float, speed: float) -> np.ndarray:
    """Write the distance run since the clip began and the current forward speed in the frame's top-left corner, white
    on a dark box (so that it reads over the sky and the floor alike).

    :param frame: (h, w, 3) uint8 frame
    :param distance: metres along x since the segment's first step
    :param speed: the root's x velocity, m/s
    """
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.ascontiguousarray(frame, dtype=np.uint8))
    draw = ImageDraw.Draw(image)
    text = f"{distance:+.2f} m  {speed:+.2f} m/s"
    box = draw.textbbox((3, 2), text)
    draw.rectangle((box[0] - 2, box[1] - 1, box[2] + 2, box[3] + 2), fill=(20, 20, 20))
    draw.text((3, 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def episode_over_card(size: int) -> np.ndarray:
    """A grey frame reading "episode over" (shown for the padded steps after an episode ended)."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (size, size), (90, 90, 90))
    draw = ImageDraw.Draw(image)
    text = "episode over"
    box = draw.textbbox((0, 0), text)
    draw.text(((size - box[2]) / 2, (size - box[3]) / 2), text, fill=(255, 255, 255))
    return np.asarray(image)


def encode_clip(frames: list[np.ndarray], path: Path, fps: float, threads: int = 1) -> None:
    """Write frames as a WebM (VP8) clip, atomically (a temporary file, then renamed).

    :param frames: (h, w, 3) uint8 frames, h and w multiples of 16
    :param path: the ``.webm`` file
    :param fps: frames per second
    :param threads: encoder threads; 1, since a clip of a few dozen small frames gains nothing from more, and on a
        machine whose cores are busy with training libvpx's worker threads make encoding about ten times slower;
        0 lets ffmpeg choose
    """
    import imageio_ffmpeg

    height, width = frames[0].shape[:2]
    tmp = path.with_name(path.stem + ".tmp" + CLIP_SUFFIX)
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (width, height), fps=fps, codec="libvpx", pix_fmt_out="yuv420p", quality=None, macro_block_size=16,
        output_params=["-b:v", "800k", "-auto-alt-ref", "0", "-deadline", "realtime", "-threads", str(int(threads))],
        ffmpeg_log_level="error",
    )  # fmt: skip
    writer.send(None)
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
    writer.close()
    os.replace(tmp, path)


@dataclass(frozen=True)
class EnvMaker:
    """Builds the env clips are drawn with (picklable, so that a renderer process can build its own).

    :param env_id: the env's id
    :param env_kwargs: its keyword arguments
    """

    env_id: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    def __call__(self) -> Any:
        from sb3_lemur.env_util import make_mo_env

        return make_mo_env(self.env_id, render_mode="rgb_array", **self.env_kwargs)


def _draw_query(renderer: ClipRenderer, env: Any, job: tuple[list[Path], list[np.ndarray], list[Any]]) -> None:
    paths, observations, masks = job
    env.reset(seed=0)
    paths[0].parent.mkdir(parents=True, exist_ok=True)
    for path, obs, mask in zip(paths, observations, masks):
        encode_clip(renderer.render_segment(env, obs, mask), path, renderer.clip_fps, renderer.encoder_threads)


def _render_process(renderer: ClipRenderer, jobs: Any, results: Any) -> None:
    """A renderer process: draws the queries it is sent, one at a time, and answers each with its error or None.

    :param renderer: a copy of the run's renderer (its settings; its queues and thread stay in the training process)
    """
    env = None
    try:  # made before the first query arrives, so that its GL context is not part of the labeller's first wait
        env = renderer.new_env()
    except Exception:  # noqa: BLE001 - made again, and its error reported, with the first query
        env = None
    while (job := jobs.get()) is not None:
        try:
            if env is None:
                env = renderer.new_env()
            _draw_query(renderer, env, job)
            results.put(None)
        except Exception as error:  # noqa: BLE001 - reported on the page
            results.put(f"{type(error).__name__}: {error}")
    if env is not None:
        env.close()


class ClipRenderer:
    """Renders the clips of the next queries of the watched teachers ahead of the labeller, in a worker thread or a
    separate process (so that drawing MuJoCo frames does not slow training down).

    The queue is bounded: only each teacher's next ``render_ahead`` unanswered queries (in serving order) are drawn;
    a query the page asks for out of turn is drawn first.

    :param make_env: builds an env with ``render_mode="rgb_array"`` (called once, where the frames are drawn: MuJoCo's
        GL context belongs to the thread that made it); picklable (an :class:`EnvMaker`) with ``in_process=False``
    :param fps: clip frame rate
    :param frame_size: clip height and width in pixels (a multiple of 16)
    :param render_ahead: queries per teacher drawn ahead of the labeller
    :param in_process: draw in a thread of this process (True) or in a separate process (False)
    :param shadows: draw MuJoCo's shadows (off by default: on software GL they cost most of each frame)
    :param reflections: draw MuJoCo's floor reflections (off by default)
    :param frame_stride: draw every ``frame_stride``-th step of a segment (1: every step); the clip's frame rate is
        divided by it, so that a clip lasts as long as its segment would at ``fps``
    :param encoder_threads: threads of the VP8 encoder (see :func:`encode_clip`)
    :param overlay: on envs whose body runs along x (MuJoCo locomotion), write the distance run since the clip began
        and the current forward speed on each frame (:func:`draw_motion_overlay`)
    """

    def __init__(
        self, make_env: Callable[[], Any], fps: int = 15, frame_size: int = 256, render_ahead: int = 8,
        in_process: bool = True, shadows: bool = False, reflections: bool = False, frame_stride: int = 1,
        encoder_threads: int = 1, overlay: bool = True,
    ):  # fmt: skip
        if int(frame_stride) < 1:
            raise ValueError(f"frame_stride must be a positive integer (1 draws every step), got {frame_stride!r}")
        self.make_env = make_env
        self.fps = fps
        self.frame_size = frame_size
        self.render_ahead = int(render_ahead)
        self.in_process = in_process
        self.shadows = bool(shadows)
        self.reflections = bool(reflections)
        self.frame_stride = int(frame_stride)
        self.encoder_threads = int(encoder_threads)
        self.overlay = bool(overlay)
        self._teachers: list[HumanTeacher] = []
        self._urgent: collections.deque[tuple[HumanTeacher, Query]] = collections.deque()
        self._state: dict[tuple[str, int], str] = {}
        self._errors: dict[tuple[str, int], str] = {}
        self._wake = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self._process: Any = None
        self._jobs: Any = None
        self._results: Any = None
        self.render_seconds: list[float] = []  # wall time of each query drawn

    def __getstate__(self) -> dict[str, Any]:
        """The settings only (what a renderer process needs): queues, locks, threads and teachers stay here."""
        keep = ("make_env", "fps", "frame_size", "shadows", "reflections", "frame_stride", "encoder_threads", "overlay")
        return {key: getattr(self, key) for key in keep}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state.pop("make_env"), **state)  # type: ignore[misc]

    def new_env(self) -> Any:
        """An env to draw with: made by ``make_env``, looking through its tracking camera, at the clip's size."""
        env = self.make_env()
        set_mujoco_view(env, self.frame_size, self.shadows, self.reflections)
        use_tracking_camera(env)
        return env

    @property
    def clip_fps(self) -> float:
        """The frame rate clips are encoded at: ``fps`` divided by the frame stride."""
        return self.fps / self.frame_stride

    @staticmethod
    def clip_dir(teacher: HumanTeacher) -> Path:
        """Where a teacher's clips are cached."""
        if teacher.dataset is None:
            raise ValueError(f"teacher {teacher.name!r} has no dataset yet: attach it first")
        return teacher.dataset.directory.absolute() / "clips"  # absolute: Flask resolves relative paths elsewhere

    def path(self, teacher: HumanTeacher, query_id: int, side: str) -> Path:
        """The clip file of one side (``"0"`` left, ``"1"`` right) of a query."""
        return self.clip_dir(teacher) / f"{query_id}-{side}{CLIP_SUFFIX}"

    def _drawn(self, teacher: HumanTeacher, query_id: int) -> bool:
        return all(self.path(teacher, query_id, side).exists() for side in "01")

    def watch(self, teacher: HumanTeacher) -> None:
        """Draw the teacher's next unanswered queries, now and whenever it is asked or answers."""
        with self._wake:
            self._teachers.append(teacher)
            self._wake.notify()
        teacher.listeners.append(lambda _teacher, _queries: self._notify())

    def _notify(self) -> None:
        with self._wake:
            self._wake.notify()

    def status(self, teacher: HumanTeacher, query: Query) -> str:
        """``"ready"``, ``"rendering"``, ``"queued"`` or ``"failed"``; a query not drawn yet is drawn next."""
        key = (teacher.name, query.query_id)
        with self._wake:
            state = self._state.get(key)
            if state in ("rendering", "failed"):
                return state
            if self._drawn(teacher, query.query_id):
                self._state[key] = "ready"
                return "ready"
            if state is None or state == "ready":
                self._state[key] = "queued"
            self._urgent.appendleft((teacher, query))
            self._wake.notify()
            return "queued"

    def error(self, teacher: HumanTeacher, query_id: int) -> str | None:
        """Why a clip failed, if it did."""
        return self._errors.get((teacher.name, query_id))

    def _next_job(self) -> tuple[HumanTeacher, Query] | None:
        """The next query to draw (the page's request first, then each teacher's next ones), or None; called locked."""
        while self._urgent:
            teacher, query = self._urgent.popleft()
            key = (teacher.name, query.query_id)
            if query.state == "queued" and self._state.get(key) == "queued" and not self._drawn(teacher, query.query_id):
                return teacher, query
        for teacher in self._teachers:
            for query in teacher.unanswered()[: self.render_ahead]:
                key = (teacher.name, query.query_id)
                if self._state.get(key) in ("ready", "rendering", "failed"):
                    continue
                if self._drawn(teacher, query.query_id):
                    self._state[key] = "ready"
                    continue
                self._state[key] = "queued"
                return teacher, query
        return None

    def start(self) -> None:
        """Start the worker thread (and the renderer process, unless ``in_process``)."""
        if self._thread is None:
            self._stop = False
            if not self.in_process:
                self._start_process()
            self._thread = threading.Thread(target=self._run, name="lemur-clip-renderer", daemon=True)
            self._thread.start()

    def _start_process(self) -> None:
        import multiprocessing

        context = multiprocessing.get_context("spawn")  # a fresh process: no copy of training's threads or GL state
        self._jobs, self._results = context.Queue(maxsize=1), context.Queue(maxsize=1)
        self._process = context.Process(
            target=_render_process, args=(self, self._jobs, self._results),
            name="lemur-clip-renderer", daemon=True,
        )  # fmt: skip
        self._process.start()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the worker thread and process (the clip being rendered is finished first)."""
        with self._wake:
            self._stop = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self._process is not None:
            try:
                self._jobs.put(None, timeout=1.0)
            except Exception:  # noqa: BLE001 - a full or broken queue: the process is ended below
                pass
            self._process.join(timeout)
            if self._process.is_alive():
                self._process.terminate()
            self._process = None

    def _draw_remote(self, job: tuple[list[Path], list[np.ndarray], list[Any]]) -> None:
        import queue

        if self._process is None or not self._process.is_alive():
            self._start_process()
        self._jobs.put(job)
        while True:
            try:
                error = self._results.get(timeout=0.5)
                break
            except queue.Empty:
                if not self._process.is_alive():
                    self._process = None
                    raise RuntimeError("the clip renderer process died") from None
        if error is not None:
            raise RuntimeError(error)

    def render_segment(self, env: Any, observations: np.ndarray, mask: np.ndarray | None) -> list[np.ndarray]:
        """The frames of one segment: the state after each step (``next_observations``), "episode over" when padded.

        :param env: an env made by ``make_env``
        :param observations: (H, obs_dim) the observations to draw
        :param mask: (H,) True where the step is padding after the episode ended, or None
        """
        setter = state_setter_for(env)
        unwrapped = env.unwrapped
        # The observations leave out the root's x (MuJoCo locomotion): integrate it from the root's x velocity, so that
        # the body moves over the floor as it did (forward speed is an objective a person must be able to see).
        moves = _observes_no_root_x(unwrapped)
        x = 0.0
        card = None
        frames = []
        for t, observation in enumerate(observations):
            drawn = t % self.frame_stride == self.frame_stride - 1 or t == len(observations) - 1
            if mask is not None and mask[t]:
                card = episode_over_card(self.frame_size) if card is None else card
                if drawn:
                    frames.append(card)
                continue
            setter(unwrapped, observation)  # every step, drawn or not: x integrates each step's velocity
            if moves:
                x += float(unwrapped.data.qvel[0]) * float(unwrapped.dt)
            if not drawn:
                continue
            if moves:
                qpos = np.array(unwrapped.data.qpos, dtype=np.float64)
                qpos[0] = x
                unwrapped.set_state(qpos, np.array(unwrapped.data.qvel, dtype=np.float64))
            frame = _fit(env.render(), self.frame_size)
            if moves and self.overlay:
                frame = draw_motion_overlay(frame, x, float(unwrapped.data.qvel[0]))
            frames.append(frame)
        return frames

    def _run(self) -> None:
        env = None
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._stop or self._has_job(), timeout=1.0)
                if self._stop:
                    break
                found = self._next_job()
                if found is None:
                    continue
                teacher, query = found
                key = (teacher.name, query.query_id)
                self._state[key] = "rendering"
            started = time.perf_counter()
            try:
                job = (
                    [self.path(teacher, query.query_id, side) for side in "01"],
                    [query.segments[side]["next_observations"] for side in "01"],
                    [query.mask(side) for side in "01"],
                )
                if self.in_process:
                    if env is None:
                        env = self.new_env()
                    _draw_query(self, env, job)
                else:
                    self._draw_remote(job)
                state = "ready"
                self.render_seconds.append(time.perf_counter() - started)
            except Exception as error:  # noqa: BLE001 - shown on the page; the worker goes on with the next query
                self._errors[key] = f"{type(error).__name__}: {error}"
                state = "failed"
            with self._wake:
                self._state[key] = state
        if env is not None:
            env.close()

    def _has_job(self) -> bool:
        if self._urgent:
            return True
        for teacher in self._teachers:
            for query in teacher.unanswered()[: self.render_ahead]:
                if self._state.get((teacher.name, query.query_id)) not in ("ready", "rendering", "failed"):
                    return True
        return False

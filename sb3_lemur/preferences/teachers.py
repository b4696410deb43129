"""Teachers that answer preference queries: the protocol, the B-Pref scripted teacher, and the panel that holds them."""

from __future__ import annotations

import inspect
import math
from collections.abc import Iterable, Iterator, Sequence
from typing import Protocol, TypeGuard, runtime_checkable

import numpy as np

from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.scalarization import check_weight

PREFERS_FIRST = 0.0
PREFERS_SECOND = 1.0
EQUAL = 0.5
SKIPPED = float("nan")


@runtime_checkable
class Teacher(Protocol):
    """Anything that answers pairwise preference queries over trajectory segments.

    Labels follow the paper's Eq. 1: for each pair ``(first[i], second[i])`` the answer is ``1.0`` when the second
    segment is preferred, ``0.0`` when the first is, ``0.5`` when both are equally preferable, and ``nan`` when the
    query is skipped (no answer; it is not stored and costs no training signal).

    :class:`ScriptedTeacher` is one implementation, reading the ground-truth native rewards. A human teacher (a
    labelling UI, a crowd-sourcing bridge) implements the same protocol and plugs in without touching the learner: it
    shows the segments (observations, actions) and returns the answers; it ignores ``native_rewards``, which are None
    when the segments come from a source without ground truth.

    Attributes:

    - ``name``: unique within a :class:`TeacherPanel`; names the teacher's preference dataset and reward model.
    - ``anchor``: (d,) the teacher's declared preference anchor on the simplex of native objectives. The reward model
      predicts the native objective vector and projects it on this anchor to obtain the teacher's utility.

    Query weights (the paper's Appendix E): the learner may ask each query at a weight ``w`` drawn from
    Dirichlet(kappa * anchor), passed as ``label(..., weight=w)`` ((B, d), one row per query); the teacher answers as if
    its utility were ``w . r``. A teacher that cannot answer at a weight (a person) either has no ``weight`` parameter
    or sets ``answers_at_weight = False``: it is then asked without one, answers at its anchor, and the dataset records
    the anchor as the weight of its labels (see :func:`ask_teacher`).
    """

    name: str
    anchor: np.ndarray

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int) -> np.ndarray:
        """Answer B queries (an implementation may add a keyword ``weight=None``, see the class docstring).

        :param first: the B first segments sigma^0
        :param second: the B second segments sigma^1
        :param step: the environment step at which the queries are asked (a teacher may change its mind over time)
        :return: (B,) float labels in {0, 0.5, 1} or nan (skipped)
        """
        ...


class WeightedTeacher(Teacher, Protocol):
    """A :class:`Teacher` whose ``label`` answers at a given weight (B-Pref's scripted teachers)."""

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int, weight: np.ndarray | None = None) -> np.ndarray:
        """Answer B queries, at the (B, d) weights ``weight`` (None: at the anchor)."""


def answers_at_weight(teacher: Teacher) -> TypeGuard[WeightedTeacher]:
    """Whether a teacher answers queries at a given weight: its ``label`` takes a ``weight`` keyword (or ``**kwargs``)
    and it does not set ``answers_at_weight = False``.

    :param teacher: any :class:`Teacher`
    """
    if getattr(teacher, "answers_at_weight", True) is False:
        return False
    try:
        parameters = inspect.signature(teacher.label).parameters
    except (TypeError, ValueError):
        return False
    return "weight" in parameters or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values())


def ask_teacher(
    teacher: Teacher, first: SegmentBatch, second: SegmentBatch, step: int, weights: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """Ask B queries at the given weights; a teacher that cannot answer at a weight is asked at its anchor.

    :param teacher: the teacher
    :param first: the B first segments
    :param second: the B second segments
    :param step: environment step of the queries
    :param weights: (B, d) query weights, or None to ask at the anchor
    :return: ``(labels, used)``: the (B,) answers and the (B, d) float32 weights they were given at
    """
    anchor = np.asarray(teacher.anchor, dtype=np.float32).reshape(-1)
    if weights is None or not answers_at_weight(teacher):
        return teacher.label(first, second, step), np.repeat(anchor[None], len(first), axis=0)
    weights = np.asarray(weights, dtype=np.float32)
    return teacher.label(first, second, step, weight=weights), weights


def _check_step(step: int, name: str = "step") -> int:
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)):
        raise ValueError(f"{name} must be an integer number of environment steps, got {step!r}")
    if step < 0:
        raise ValueError(f"{name} must be >= 0 (environment steps), got {step}")
    return int(step)


class WeightSchedule:
    """Piecewise-constant weights over environment steps: a teacher whose preferences change during the run.

    ``WeightSchedule([(0, w0), (T, w1)])`` uses ``w0`` for steps in [0, T) and ``w1`` from step T on.

    :param changes: ``(step, weight)`` pairs; the first step must be 0, steps strictly increasing, every weight on the
        simplex and of the same length
    """

    def __init__(self, changes: Sequence[tuple[int, Sequence[float] | np.ndarray]]) -> None:
        if len(changes) == 0:
            raise ValueError("WeightSchedule needs at least one (step, weight) pair, e.g. WeightSchedule([(0, [0.5, 0.5])])")
        steps: list[int] = []
        weights: list[np.ndarray] = []
        for index, change in enumerate(changes):
            if len(change) != 2:
                raise ValueError(f"WeightSchedule entry {index} is {change!r}: pass (step, weight) pairs")
            step, weight = change
            step = _check_step(step, name=f"step of WeightSchedule entry {index}")
            if steps and step <= steps[-1]:
                raise ValueError(f"WeightSchedule steps must be strictly increasing, got {step} after {steps[-1]}")
            expected_dim = len(weights[0]) if weights else None
            weights.append(check_weight(weight, expected_dim, name=f"weight of WeightSchedule entry {index}"))
            steps.append(step)
        if steps[0] != 0:
            raise ValueError(f"the first WeightSchedule step must be 0 (weights from the start), got {steps[0]}")
        self.steps = np.asarray(steps, dtype=np.int64)
        self.weights = np.stack(weights)  # (n_changes, d)

    @property
    def dim(self) -> int:
        """d, the number of native objectives the weights cover."""
        return self.weights.shape[1]

    @property
    def initial(self) -> np.ndarray:
        """The weight in force at step 0."""
        return self.weights[0].copy()

    def weights_at(self, step: int) -> np.ndarray:
        """The weight in force at an environment step.

        :param step: environment step (>= 0)
        :return: (d,) float32 weight
        """
        step = _check_step(step)
        index = int(np.searchsorted(self.steps, step, side="right")) - 1
        return self.weights[index].copy()

    def __repr__(self) -> str:
        changes = ", ".join(f"({s}, {w.tolist()})" for s, w in zip(self.steps.tolist(), self.weights))
        return f"WeightSchedule([{changes}])"


PRESETS: dict[str, dict[str, float]] = {
    # The B-Pref simulated teachers (Lee et al., 2021). ``skip_threshold`` and ``equal_threshold`` are fractions of the
    # ``scale`` given to ScriptedTeacher.from_preset (a typical ``|segment utility|``).
    "oracle": {"beta": math.inf, "gamma": 1.0, "eps": 0.0, "skip_threshold": 0.0, "equal_threshold": 0.0},
    "stoc": {"beta": 1.0, "gamma": 1.0, "eps": 0.0, "skip_threshold": 0.0, "equal_threshold": 0.0},
    "mistake": {"beta": math.inf, "gamma": 1.0, "eps": 0.1, "skip_threshold": 0.0, "equal_threshold": 0.0},
    "skip": {"beta": math.inf, "gamma": 1.0, "eps": 0.0, "skip_threshold": 0.1, "equal_threshold": 0.0},
    "myopic": {"beta": math.inf, "gamma": 0.9, "eps": 0.0, "skip_threshold": 0.0, "equal_threshold": 0.0},
    "equal": {"beta": math.inf, "gamma": 1.0, "eps": 0.0, "skip_threshold": 0.0, "equal_threshold": 0.1},
}


# How a scripted teacher answers a query asked at a weight: at that weight, or by its own (a simulated person).
ANSWERS_AT = ("asked", "own")


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # exp(-log(1 + exp(-x))) never overflows, whatever the sign of x
    return np.exp(-np.logaddexp(0.0, -x))


class ScriptedTeacher:
    """The B-Pref simulated teacher (Lee et al., 2021) on the ground-truth utility ``u_t = w . r_native(s_t, a_t)``.

    Per pair, with ``U`` the undiscounted segment utility and ``D`` the myopic one, ``sum_t gamma^(H-1-t) u_t`` (the
    latest steps weigh most):

    1. skipped (nan) when ``skip_threshold > 0`` and ``max(U0, U1) <= skip_threshold`` (B-Pref keeps a query only when
       one of its segments is clearly good);
    2. equal (0.5) when ``|U0 - U1| < equal_threshold``;
    3. otherwise, with ``beta = inf``: 1 if ``D1 > D0``, 0 if ``D1 < D0``, 0.5 on an exact tie; with finite beta:
       ``label ~ Bernoulli(sigmoid(beta * (D1 - D0)))``;
    4. then a mistake: with probability ``eps`` a 0 or 1 label is flipped (equal and skipped answers are never flipped).

    Segments that end in termination are padded with the absorbing state (``segments.absorbing``); the teacher scores
    each padded step with zero native reward, so ``u_t = 0`` there. Zero is what the episode earns after it ended, and
    it is the value SB3's bootstrap-free target gives a terminal state, so "fell after k steps" is worth the k steps'
    utilities and nothing more: on an env with a healthy bonus (Hopper) falling early loses the bonus of the padded steps.

    Query weights: ``label(..., weight=w)`` answers query i with the utility ``w_i . r`` instead, moved by however far
    the teacher's true weight has drifted from its anchor: ``w_i + (weights_at(t) - anchor)``, clipped at 0 and
    renormalised (so a stationary teacher whose anchor is its weight answers exactly at ``w_i``, and a teacher that
    changed its mind still answers with its new preferences around the asked weight).

    A simulated person (``answers_at="own"``): the teacher is asked at a weight, as LEMUR asks, but ignores it and
    answers every query by its own fixed utility ``weights_at(t) . r``, as a person asked "which clip do you prefer?"
    would. The learner still records the asked weight as the label's (the harshest reading: it believes the answer was
    given at that trade-off); ``bench/hidden_weight.py`` measures how well the weight-conditioned model recovers such a
    teacher's utility.

    Non-stationary teachers: ``weights`` may be a :class:`WeightSchedule`; a query asked at step ``t`` is answered with
    ``weights.weights_at(t)``. The ``anchor`` that the learner is told defaults to the initial weights and does not
    follow later changes: the learner is not informed when a teacher changes its mind.

    :param name: unique name of the teacher
    :param weights: (d,) weight on the native-objective simplex, or a :class:`WeightSchedule`
    :param beta: rationality; ``inf`` for a deterministic teacher, a finite positive value for Bradley-Terry noise
    :param gamma: myopia discount in (0, 1]; 1 weighs every step equally
    :param eps: probability of a mistake (flipped label), in [0, 1]
    :param skip_threshold: skip queries whose better segment's utility does not exceed it; 0 never skips
    :param equal_threshold: answer 0.5 when the segment utilities differ by less; 0 only on exact ties
    :param anchor: the declared anchor on the d-simplex; defaults to the initial weights
    :param seed: seed of the teacher's own generator (labels are reproducible given the seed and the queries)
    :param answers_at: ``"asked"`` (B-Pref's teacher: each query at the weight it is asked at) or ``"own"`` (a simulated
        person: every query by its own weights, whatever weight it is asked at)
    """

    def __init__(
        self,
        name: str,
        weights: Sequence[float] | np.ndarray | WeightSchedule,
        *,
        beta: float = float("inf"),
        gamma: float = 1.0,
        eps: float = 0.0,
        skip_threshold: float = 0.0,
        equal_threshold: float = 0.0,
        anchor: Sequence[float] | np.ndarray | None = None,
        seed: int | None = None,
        answers_at: str = "asked",
    ) -> None:
        if not isinstance(name, str) or not name:
            raise ValueError(f"a teacher needs a non-empty string name, got {name!r}")
        if not beta > 0:
            raise ValueError(f"beta must be > 0 (inf for a deterministic teacher), got {beta}")
        if not (0.0 < gamma <= 1.0):
            raise ValueError(f"gamma must lie in (0, 1] (1 for a non-myopic teacher), got {gamma}")
        if not (0.0 <= eps <= 1.0):
            raise ValueError(f"eps is a mistake probability and must lie in [0, 1], got {eps}")
        if not math.isfinite(skip_threshold):
            raise ValueError(f"skip_threshold must be finite (0 disables skipping), got {skip_threshold}")
        if not (math.isfinite(equal_threshold) and equal_threshold >= 0.0):
            raise ValueError(f"equal_threshold must be finite and >= 0 (0 disables it), got {equal_threshold}")
        if answers_at not in ANSWERS_AT:
            raise ValueError(f"answers_at must be one of {', '.join(ANSWERS_AT)}, got {answers_at!r}")
        self.name = name
        self.answers_at = answers_at
        self.schedule = weights if isinstance(weights, WeightSchedule) else WeightSchedule([(0, weights)])
        initial = self.schedule.initial
        self.anchor = initial if anchor is None else check_weight(anchor, len(initial), name=f"anchor of teacher {name!r}")
        self.beta = float(beta)
        self.gamma = float(gamma)
        self.eps = float(eps)
        self.skip_threshold = float(skip_threshold)
        self.equal_threshold = float(equal_threshold)
        self.rng = np.random.default_rng(seed)

    @classmethod
    def from_preset(
        cls,
        preset: str,
        name: str,
        weights: Sequence[float] | np.ndarray | WeightSchedule,
        scale: float = 1.0,
        seed: int | None = None,
        *,
        anchor: Sequence[float] | np.ndarray | None = None,
        answers_at: str = "asked",
    ) -> ScriptedTeacher:
        """Build one of the B-Pref teachers: oracle, stoc, mistake, skip, myopic or equal (see :data:`PRESETS`).

        :param preset: the preset's name
        :param name: unique name of the teacher
        :param weights: (d,) weight or a :class:`WeightSchedule`
        :param scale: a typical ``|segment utility|``, e.g. the mean return of a segment of length H in the buffer (B-Pref
            uses the mean episode return times H / episode length); the skip and equal thresholds are 0.1 * scale
        :param seed: seed of the teacher's generator
        :param anchor: the declared anchor; defaults to the initial weights
        :param answers_at: ``"asked"`` or ``"own"`` (see the class docstring)
        """
        if preset not in PRESETS:
            raise ValueError(f"unknown teacher preset {preset!r}: use one of {', '.join(PRESETS)}")
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive typical |segment utility|, got {scale}")
        settings = dict(PRESETS[preset])
        settings["skip_threshold"] *= scale
        settings["equal_threshold"] *= scale
        return cls(name, weights, anchor=anchor, seed=seed, answers_at=answers_at, **settings)

    def reseed(self, seed: int | None) -> None:
        """Restart the teacher's generator.

        :param seed: the new seed
        """
        self.rng = np.random.default_rng(seed)

    def weights_at(self, step: int) -> np.ndarray:
        """The ground-truth weight the teacher answers with at an environment step.

        :param step: environment step
        """
        return self.schedule.weights_at(step)

    def query_weights(self, weight: np.ndarray, step: int) -> np.ndarray:
        """The weights the teacher really answers B queries asked at ``weight`` with (see the class docstring).

        :param weight: (B, d) or (d,) asked weights
        :param step: environment step
        :return: (B, d) float64 rows on the simplex
        """
        asked = np.atleast_2d(np.asarray(weight, dtype=np.float64))
        drift = self.weights_at(step).astype(np.float64) - self.anchor.astype(np.float64)
        moved = np.clip(asked + drift, 0.0, None)
        totals = moved.sum(axis=1, keepdims=True)
        return np.where(totals > 0, moved / np.where(totals > 0, totals, 1.0), asked)

    def utilities(self, segments: SegmentBatch, step: int, weight: np.ndarray | None = None) -> np.ndarray:
        """Per-step ground-truth utilities ``w . r_native`` of a batch of segments.

        :param segments: B segments with native rewards
        :param step: environment step (selects the weight)
        :param weight: (B, d) or (d,) query weights (see :meth:`query_weights`); None uses the teacher's weight at ``step``
        :return: (B, H) float64
        """
        if segments.native_rewards is None:
            raise ValueError(
                f"scripted teachers need native rewards: teacher {self.name!r} got segments without native_rewards; "
                "cut segments from a buffer that stores them (sample_segments does) or use a human teacher"
            )
        native = np.asarray(segments.native_rewards, dtype=np.float64)
        own = self.weights_at(step).astype(np.float64)
        if native.ndim != 3 or native.shape[-1] != len(own):
            raise ValueError(
                f"teacher {self.name!r} has weights of length {len(own)}, expected {native.shape[-1]} "
                f"(got native_rewards of shape {native.shape}, (B, H, d)): give the teacher one weight per native objective"
            )
        if weight is None:
            utilities = native @ own
        else:
            rows = self.query_weights(weight, step)
            if rows.shape[1] != native.shape[-1] or len(rows) not in (1, len(native)):
                raise ValueError(
                    f"teacher {self.name!r} was asked at weights of shape {rows.shape}, expected ({len(native)}, "
                    f"{native.shape[-1]}): pass one weight per query over the native objectives"
                )
            utilities = np.einsum("bhd,bd->bh", native, np.broadcast_to(rows, (len(native), rows.shape[1])))
        if segments.absorbing is not None:
            # The absorbing state after a termination is worth zero native reward (see the class docstring).
            utilities = np.where(segments.absorbing_mask, 0.0, utilities)
        return utilities

    def label(self, first: SegmentBatch, second: SegmentBatch, step: int, weight: np.ndarray | None = None) -> np.ndarray:
        """Answer B queries (see the class docstring for the rules).

        :param first: the B first segments sigma^0 (with native rewards)
        :param second: the B second segments sigma^1 (with native rewards)
        :param step: the environment step at which the queries are asked
        :param weight: (B, d) per-query weights to answer at (the paper's Dirichlet draws), or None for the teacher's
            own weight; ignored when ``answers_at == "own"``
        :return: (B,) float32 labels: 1 = second preferred, 0 = first, 0.5 = equal, nan = skipped
        """
        if self.answers_at == "own":
            weight = None
        u0 = self.utilities(first, step, weight)
        u1 = self.utilities(second, step, weight)
        if u0.shape != u1.shape:
            raise ValueError(
                f"first and second segments must have the same (B, H), got {u0.shape} and {u1.shape}: pair them one to one"
            )
        n_pairs, horizon = u0.shape
        total0, total1 = u0.sum(axis=1), u1.sum(axis=1)
        discount = self.gamma ** np.arange(horizon - 1, -1, -1, dtype=np.float64)
        difference = u1 @ discount - u0 @ discount

        # Both draws are made for every pair, so the generator's stream depends only on the number of queries.
        bernoulli_draws = self.rng.random(n_pairs)
        mistake_draws = self.rng.random(n_pairs)

        if math.isinf(self.beta):
            labels = np.where(difference > 0, PREFERS_SECOND, np.where(difference < 0, PREFERS_FIRST, EQUAL))
        else:
            labels = (bernoulli_draws < _sigmoid(self.beta * difference)).astype(np.float64)
        mistaken = (mistake_draws < self.eps) & (labels != EQUAL)
        labels = np.where(mistaken, 1.0 - labels, labels)
        labels = np.where(np.abs(total0 - total1) < self.equal_threshold, EQUAL, labels)
        if self.skip_threshold > 0:
            labels = np.where(np.maximum(total0, total1) <= self.skip_threshold, SKIPPED, labels)
        return labels.astype(np.float32)

    def __repr__(self) -> str:
        return (
            f"ScriptedTeacher({self.name!r}, {self.schedule!r}, beta={self.beta}, gamma={self.gamma}, eps={self.eps}, "
            f"skip_threshold={self.skip_threshold}, equal_threshold={self.equal_threshold}, anchor={self.anchor.tolist()}, "
            f"answers_at={self.answers_at!r})"
        )


class TeacherPanel:
    """The ordered, growable set of teachers of a run: teacher j answers for component j of the learned vector reward.

    Teachers may join mid-run with :meth:`add`; their order (and so each teacher's index) never changes.

    :param teachers: the initial teachers
    """

    def __init__(self, teachers: Iterable[Teacher] = ()) -> None:
        self._teachers: list[Teacher] = []
        self._index: dict[str, int] = {}
        for teacher in teachers:
            self.add(teacher)

    def add(self, teacher: Teacher) -> int:
        """Append a teacher.

        :param teacher: anything implementing :class:`Teacher`
        :return: its index j
        :raises ValueError: when the name is taken, or its anchor is off the simplex or of another length than the
            other teachers' anchors
        """
        if not isinstance(teacher, Teacher):
            raise ValueError(f"{teacher!r} is not a Teacher: give it a name, an anchor and a label(first, second, step)")
        name = teacher.name
        if name in self._index:
            raise ValueError(f"a teacher named {name!r} is already in the panel: give each teacher a unique name")
        expected_dim = self.dim if self._teachers else None
        if expected_dim is not None and np.asarray(teacher.anchor).reshape(-1).shape[0] != expected_dim:
            raise ValueError(
                f"teacher {name!r} has an anchor of length {np.asarray(teacher.anchor).size}, expected {expected_dim} "
                "(the panel's native objectives): give every teacher one anchor entry per native objective"
            )
        check_weight(teacher.anchor, expected_dim, name=f"anchor of teacher {name!r}")
        self._index[name] = len(self._teachers)
        self._teachers.append(teacher)
        return len(self._teachers) - 1

    @property
    def names(self) -> list[str]:
        """The teachers' names, in panel order."""
        return [teacher.name for teacher in self._teachers]

    @property
    def dim(self) -> int | None:
        """d, the length of the anchors, or None for an empty panel."""
        if not self._teachers:
            return None
        return int(np.asarray(self._teachers[0].anchor).size)

    @property
    def anchors(self) -> np.ndarray:
        """(m, d) float32 anchors in panel order ((0, 0) when empty)."""
        if not self._teachers:
            return np.zeros((0, 0), dtype=np.float32)
        return np.stack([np.asarray(teacher.anchor, dtype=np.float32).reshape(-1) for teacher in self._teachers])

    def index(self, name: str) -> int:
        """The index j of a teacher.

        :param name: the teacher's name
        """
        if name not in self._index:
            raise KeyError(f"no teacher named {name!r} in the panel (teachers: {', '.join(self.names) or 'none'})")
        return self._index[name]

    def __len__(self) -> int:
        return len(self._teachers)

    def __iter__(self) -> Iterator[Teacher]:
        return iter(list(self._teachers))

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, key: int | str) -> Teacher:
        if isinstance(key, str):
            return self._teachers[self.index(key)]
        return self._teachers[key]

    def __repr__(self) -> str:
        return f"TeacherPanel({self.names})"

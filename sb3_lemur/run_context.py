"""The run as its parts see it: :class:`RunContext`, the public members of a run (a
:class:`~sb3_lemur.runner.Runner`) that reward sources, populations, recipes, run parts, the run store and
the baselines read and call.

It is a :class:`~typing.Protocol`: the parts type their ``run`` argument with it and never reach further into the
runner; the runner satisfies it by having these members (mypy checks it where a runner is handed to a part).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np

if TYPE_CHECKING:
    from sb3_lemur.buffers import RelabelingReplayBuffer
    from sb3_lemur.config import LemurConfig
    from sb3_lemur.populations import Population
    from sb3_lemur.preferences.schedule import FeedbackSchedule
    from sb3_lemur.preferences.segments import EpisodeStore
    from sb3_lemur.preferences.teachers import Teacher
    from sb3_lemur.recipes import Recipe, RunPart
    from sb3_lemur.reward_learner import PreferenceRewardLearner
    from sb3_lemur.reward_source import RewardSource

P = TypeVar("P", bound="RunPart")


class RunContext(Protocol):
    """What a run shows its parts: its identity and configuration, its envs and buffer, its parts (reward source,
    feedback schedule, population, the recipe's run parts), the counters they share, and the few actions a part may
    take on the run (save a checkpoint, build the population, ask whether feedback is possible).
    """

    env_id: str
    config: LemurConfig
    run_dir: Path
    seed: int
    verbose: int
    log_formats: list[str]
    algo: str
    recipe: Recipe
    env: Any  # an SB3 VecEnv
    eval_env: Any  # a Gymnasium env with a reward_space
    buffer: RelabelingReplayBuffer
    explorer: Any  # the pre-training SB3 model, None once the population exists
    source: RewardSource
    schedule: FeedbackSchedule
    population: Population | None
    parts: list[RunPart]
    explorer_timesteps: int
    unfinished_turn: int
    wall_time_s: float
    last_checkpoint_step: int
    reward: Any  # the vector reward the population optimises (a TransitionReward), None before there is one
    last_feedback_step: int | None
    sessions: int

    @property
    def learner(self) -> PreferenceRewardLearner | None:
        """The reward source's preference learner (None: none)."""

    @property
    def active(self) -> list[str]:
        """The active teachers, in reward-component order."""

    @property
    def all_teachers(self) -> list[Teacher]:
        """Every configured teacher (active or not)."""

    @property
    def oracle(self) -> bool:
        """Whether the run trains on the teachers' ground-truth utilities."""

    @property
    def num_timesteps(self) -> int:
        """Environment steps of the MORL stage so far."""

    def teacher(self, name: str) -> Teacher:
        """A configured teacher by name."""

    def ground_truth_weights(self, step: int) -> np.ndarray | None:
        """(m, d) current ground-truth weights of the active scripted teachers, or None."""

    def active_ref_point(self) -> np.ndarray | None:
        """The configured reference point restricted to the active teachers."""

    def objective_names(self) -> list[str]:
        """Names of the reward's components (log keys)."""

    def queries_used(self) -> dict[str, int]:
        """Labels stored per active teacher."""

    def pad_terminations(self) -> bool:
        """Whether query segments may end in termination."""

    def query_store(self) -> EpisodeStore:
        """Where queries are cut from."""

    def segments_available(self) -> bool:
        """Whether the query store holds one valid segment at least."""

    def budget_left(self) -> bool:
        """Whether any teacher has queries left now."""

    def member_kwargs(self) -> dict[str, Any]:
        """SB3 keyword arguments of every SAC member, as the recipe makes them from the config."""

    def make_population(self) -> Population:
        """The recipe's population, wired to the run's logs and buffer."""

    def part(self, kind: type[P]) -> P:
        """The recipe's part of type ``kind``."""

    def replay_archive(self) -> dict[str, Any]:
        """Every archived policy re-played on fresh episodes, with the front's metrics."""

    def save(self, path: Any = None, periodic: bool = False) -> None:
        """Write a checkpoint atomically."""


__all__ = ["RunContext"]

"""FPbRL (Siddique, Sinha & Zhang, 2023, "Fairness in Preference-based Reinforcement Learning") as the LEMUR paper
runs it (Appendix F): a K-dim welfare reward model learned from GGF-welfare preferences over the K = m teachers, and
one policy on ``lambda . r_hat`` with lambda the GGF weights placed worst-off first by a running return estimate.

Everything else is LEMUR's pipeline (the same k-NN pre-training explorer and shared buffer, the same segment length,
per-teacher query budget, feedback interval, evaluation and results), as the paper's comparison requires.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_lemur.baselines.ggf import RunningReturnEstimate, fairness_metrics, ggf_weights, worst_off_weights
from sb3_lemur.baselines.welfare_learner import WELFARE, WelfareRewardLearner
from sb3_lemur.baselines.welfare_ppo import WelfarePPOPopulation
from sb3_lemur.config import ConfigError
from sb3_lemur.metrics.alignment import reward_alignment
from sb3_lemur.morld.evaluation import learned_rewards
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.preferences.segments import EpisodeStore, valid_segment_starts
from sb3_lemur.preferences.teachers import TeacherPanel
from sb3_lemur.recipes import Recipe, RunPart, member_kwargs
from sb3_lemur.reward_models.training import FitResult
from sb3_lemur.reward_source import PreferenceRewardSource, RewardSource, preference_source
from sb3_lemur.run_context import RunContext
from sb3_lemur.run_store import ALIGNMENT_KEYS
from sb3_lemur.runner import Runner

# Best-permutation matching of learned components to teachers is tried for at most this many teachers (K! orders).
MAX_MATCHED_TEACHERS = 5
FAIRNESS_KEYS = ("welfare", "coefficient_of_variation", "min_objective")


class WelfareRewardSource(PreferenceRewardSource):
    """FPbRL's reward source: a K-dim welfare reward model learned from GGF-welfare preferences over the K teachers.

    A session asks up to ``queries_per_session`` welfare queries within the budget ``total_queries`` (welfare queries
    in all: each costs each teacher one judgement, so the per-teacher budget equals LEMUR's), then refits on every
    welfare label, also when the budget is spent (a joining teacher's rebuilt model must be fitted).
    """

    @property
    def welfare_learner(self) -> WelfareRewardLearner:
        """The welfare reward learner."""
        assert isinstance(self.learner, WelfareRewardLearner)
        return self.learner

    def objective_names(self, active: list[str]) -> list[str]:
        return [f"{WELFARE}_{j}" for j in range(len(active))]

    def learned_utility(self, learned: np.ndarray, index: int, anchor: np.ndarray) -> np.ndarray:
        return learned[:, index]

    def budget_left(self, step: int) -> bool:
        return self.welfare_learner.welfare_queries_used() < self.total_queries

    def feedback(self, names: list[str], step: int, store: EpisodeStore) -> dict[str, FitResult]:
        learner = self.welfare_learner
        # The budget left before this feedback session: a resumed run finishing an interrupted session at this step
        # asks only the queries of it that are not on disk yet (collect reuses the others).
        due = min(self.queries_per_session, self.total_queries - learner.welfare_queries_used(before_step=step))
        if due > 0 and len(valid_segment_starts(store, learner.segment_length, False)[0]) > 0:
            learner.collect(store, due, step)
        fits = learner.update()
        self.last_fit = {n: {"loss": f.loss, "accuracy": f.accuracy, "queries": f.n_queries} for n, f in fits.items()}
        return fits

    def state(self) -> dict[str, Any]:
        return {"join_offsets": dict(self.welfare_learner.join_offsets)}

    def load_state(self, state: dict[str, Any]) -> None:
        self.welfare_learner.join_offsets.update({k: int(v) for k, v in state.get("join_offsets", {}).items()})


def welfare_source(lemur: RunContext, panel: TeacherPanel) -> RewardSource:
    """:class:`WelfareRewardSource` on a run (its segments are never padded: the welfare model has no absorbing state).

    :param lemur: the run
    :param panel: the teachers active at step 0
    :raises ConfigError: when ``fpbrl.ggf_weights`` does not give one weight per configured teacher
    """
    weights = lemur.config.fpbrl.ggf_weights
    if weights is not None:
        try:
            ggf_weights(len(lemur.config.teachers), weights)
        except ValueError as error:
            raise ConfigError(f"fpbrl.ggf_weights: {error}") from None
    source = preference_source(WelfareRewardLearner, lemur, panel, ggf_weights=weights)
    learner = source.preference_learner
    return WelfareRewardSource(learner, source.queries_per_session, source.total_queries, source.refit_labels)


class GGFWeights(RunPart):
    """FPbRL's weighting of its one policy: lambda, the GGF weights placed worst-off first by J, a running estimate of
    the policy's learned returns per welfare component.

    On continuous actions the PPO population folds its training episodes into J at every rollout end; on discrete
    actions J folds in each turn's evaluation returns of r_hat (choice: the current policy's deterministic returns are
    already computed each turn, whereas the buffer's episodes mix the pre-training explorer's and older policies') and
    the member's weight becomes lambda. A joining teacher restarts J and makes lambda uniform.

    :param run: the FPbRL run
    """

    def __init__(self, run: RunContext):
        self.return_estimate = RunningReturnEstimate(len(run.active), run.config.fpbrl.return_decay)
        assert isinstance(run.source, WelfareRewardSource)
        self.source: WelfareRewardSource = run.source

    def current_weight(self) -> np.ndarray:
        """lambda: the GGF weights placed worst-off first by the running return estimate J."""
        return worst_off_weights(self.return_estimate.value, self.source.welfare_learner.omega)

    def after_turn(self, run: RunContext) -> None:
        population = run.population
        if isinstance(run.env.action_space, spaces.Discrete) and population is not None and population.evaluations:
            self.return_estimate.update(population.evaluations[0].learned_return)
            population.set_weight(0, self.current_weight())

    def teacher_joined(self, run: RunContext, name: str) -> None:
        self.return_estimate.reset(len(run.active))
        if run.population is not None:
            run.population.set_weight(0, self.current_weight())

    def state(self) -> dict[str, Any]:
        return {"return_estimate": self.return_estimate.state_dict()}

    def restore(self, run: RunContext, state: dict[str, Any], checkpoint: Path) -> None:
        if "return_estimate" in state:
            self.return_estimate.load_state_dict(state["return_estimate"])

    def fairness(self, run: RunContext) -> dict[str, Any]:
        """FPbRL's own figures at the last evaluation (ground truth, for reporting only), lambda, J and omega.

        :param run: the run
        """
        population = run.population
        omega = self.source.welfare_learner.omega
        figures: dict[str, Any] = dict.fromkeys(FAIRNESS_KEYS)
        if population is not None and population.evaluations and population.evaluations[0].teacher_return is not None:
            figures.update(fairness_metrics(population.evaluations[0].teacher_return, omega))
        return {
            **figures,
            "lambda": None if population is None else population.weights[0].tolist(),
            "return_estimate": self.return_estimate.value.tolist(),
            "ggf_weights": omega.tolist(),
            "welfare_queries": self.source.welfare_learner.welfare_queries_used(),
        }

    def log(self, run: RunContext, logger: Any) -> None:
        fairness = self.fairness(run)
        for key in FAIRNESS_KEYS:
            if fairness[key] is not None and np.isfinite(fairness[key]):
                logger.record(f"fairness/{key}", fairness[key])
        names = run.objective_names()
        for j, value in enumerate(fairness["lambda"] or []):
            logger.record(f"fairness/lambda_{names[j]}", value)
        for j, value in enumerate(fairness["return_estimate"]):
            logger.record(f"fairness/return_estimate_{names[j]}", value)
        logger.record(f"reward/{WELFARE}_queries", fairness["welfare_queries"])

    def results(self, run: RunContext) -> dict[str, Any]:
        matched = welfare_alignment(run, match_by_ground_truth=True)
        return {
            "fairness": self.fairness(run),
            "reward_alignment_best_permutation": None
            if matched is None
            else {k: matched[k] for k in (*ALIGNMENT_KEYS, "component_of_teacher")},
        }


def welfare_alignment(run: RunContext, match_by_ground_truth: bool = False) -> dict[str, Any] | None:
    """Reward alignment of the welfare model's components with the teachers' utilities, component j read as
    teacher j's, as every method's alignment is scored (``results.json``'s ``reward_alignment``).

    GGF is symmetric, so the welfare labels identify the components only up to a permutation. With
    ``match_by_ground_truth`` the matching of components to teachers that maximises the mean Spearman correlation
    is reported instead (at most 5 teachers; a ground-truth choice no other method gets, so ``results.json`` keeps
    it apart, as ``reward_alignment_best_permutation``). Ground truth is read for this report only.

    :param run: the FPbRL run
    :param match_by_ground_truth: pick the best permutation of components by the ground truth
    """
    population = run.population
    truth = run.ground_truth_weights(run.num_timesteps)
    if population is None or not population.evaluations or truth is None:
        return None
    episodes = [episode for evaluation in population.evaluations for episode in evaluation.episodes]
    learned = [learned_rewards(run.reward, episode) for episode in episodes]
    true: dict[str, Sequence[np.ndarray]] = {
        name: [episode.native_rewards @ truth[j] for episode in episodes] for j, name in enumerate(run.active)
    }
    k = len(run.active)
    identity = tuple(range(k))
    orders = itertools.permutations(range(k)) if match_by_ground_truth and k <= MAX_MATCHED_TEACHERS else [identity]
    best: dict[str, Any] | None = None
    for order in orders:
        predicted: dict[str, Sequence[np.ndarray]] = {
            name: [values[:, order[j]] for values in learned] for j, name in enumerate(run.active)
        }
        result = reward_alignment(predicted, true, gamma=run.config.member.gamma, policy_ids=[0] * len(episodes))
        score = result["spearman"] if np.isfinite(result["spearman"]) else -np.inf
        if best is None or score > best["_score"]:
            best = {**result, "_score": score, "component_of_teacher": dict(zip(run.active, order))}
    assert best is not None
    best.pop("_score")
    return best


def ggf_population(lemur: RunContext) -> Any:
    """One policy on ``lambda . r_hat``: SB3 PPO (:class:`WelfarePPOPopulation`) on continuous actions, a MORL/D
    population of one SAC-discrete member on discrete ones, its weight set to lambda.

    :param lemur: the FPbRL run (its :class:`GGFWeights`)
    """
    config, pop = lemur.config, lemur.config.population
    weights = lemur.part(GGFWeights)
    population: Any
    if isinstance(lemur.env.action_space, spaces.Discrete):
        population = MORLDPopulation(
            lemur.env, lemur.reward, lemur.eval_env, pop_size=1, storage=lemur.buffer, exchange_every=pop.exchange_every,
            update_passes=0, weight_adaptation=None, transfer=False, shared_buffer=True, weight_init="mean",
            objective_names=lemur.objective_names(), relabel=pop.relabel, scalarization="ws",
            eval_episodes=config.eval_episodes, gamma=config.member.gamma, teacher_weights=lemur.ground_truth_weights(0),
            teacher_names=list(lemur.active), ref_point=lemur.active_ref_point(),
            member_kwargs=member_kwargs(config, lemur.env.action_space), seed=lemur.seed, log_dir=lemur.run_dir,
            log_formats=lemur.log_formats, verbose=lemur.verbose,
        )  # fmt: skip
        population.set_weight(0, weights.current_weight())
        return population
    return WelfarePPOPopulation(
        lemur.env, lemur.reward, lemur.eval_env, lemur.buffer, config.ppo, weights.return_estimate,
        weights.current_weight, exchange_every=pop.exchange_every, eval_episodes=config.eval_episodes,
        gamma=config.member.gamma, teacher_weights=lemur.ground_truth_weights(0), teacher_names=list(lemur.active),
        ref_point=lemur.active_ref_point(), objective_names=lemur.objective_names(), seed=lemur.seed,
        device=config.device, log_dir=lemur.run_dir, log_formats=lemur.log_formats, verbose=lemur.verbose,
    )  # fmt: skip


RECIPES = {
    "fpbrl": Recipe(
        "fpbrl", welfare_source, ggf_population, section="fpbrl", pads_terminations=False, parts=(GGFWeights,),
        alignment=welfare_alignment,
    )
}  # fmt: skip


class FPbRL(Runner):
    """FPbRL on LEMUR's pipeline (``--algo fpbrl``): LEMUR's loop over the parts of :data:`RECIPES` (the name
    ``load_run`` restores FPbRL runs as; it overrides nothing).

    - Reward: :class:`WelfareRewardSource` (a :class:`~sb3_lemur.baselines.welfare_learner.WelfareRewardLearner`), one
      welfare teacher over all active teachers; ``total_queries`` welfare queries in all and ``queries_per_session``
      per session. Each welfare query costs each teacher one judgement, so the per-teacher budget equals LEMUR's.
    - Policy, continuous actions: SB3 PPO (``config.ppo``, discount ``config.member.gamma``) on ``lambda . r_hat``
      (:class:`~sb3_lemur.baselines.welfare_ppo.WelfarePPOPopulation`). A turn is ``population.exchange_every`` steps
      rounded up to whole rollouts.
    - Policy, discrete actions (LunarLander): a :class:`MORLDPopulation` of one SAC-discrete member (``config.member``).
    - lambda: :class:`GGFWeights`. The population settings PSA, transfer and ``pop_size`` do not apply (one policy).

    Reported (``results.json["fairness"]``, and ``fairness/*`` log keys): the welfare (GGF) of the evaluated policy's
    ground-truth teacher returns, their coefficient of variation (``std / |mean|``), the minimum over teachers, lambda,
    J and the GGF weights. Ground truth is read for these reports only.

    :param algo: ``"fpbrl"``; other parameters as :class:`~sb3_lemur.lemur.LEMUR` (``oracle`` must be False)
    """

    RECIPES = RECIPES

    @property
    def return_estimate(self) -> RunningReturnEstimate:
        """J, the running estimate of the policy's learned returns (:class:`GGFWeights`)."""
        return self.part(GGFWeights).return_estimate

    @property
    def welfare_learner(self) -> WelfareRewardLearner:
        """The welfare reward learner."""
        assert isinstance(self.source, WelfareRewardSource)
        return self.source.welfare_learner

    def current_weight(self) -> np.ndarray:
        """lambda: the GGF weights placed worst-off first by J."""
        return self.part(GGFWeights).current_weight()

    def fairness(self) -> dict[str, Any]:
        """FPbRL's own figures at the last evaluation (see :meth:`GGFWeights.fairness`)."""
        return self.part(GGFWeights).fairness(self)


__all__ = [
    "RECIPES", "FPbRL", "GGFWeights", "WelfareRewardSource", "ggf_population", "welfare_alignment", "welfare_source",
]  # fmt: skip

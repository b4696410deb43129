"""MORAL (Peschl et al., AAMAS 2022) as the LEMUR paper runs it: experts, AIRL per teacher, an active BT weight
posterior, one SAC on the posterior-mean scalarisation of the frozen AIRL rewards."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_lemur.baselines.airl import (
    AdversarialIRL,
    AIRLDiscriminator,
    Demonstrations,
    FrozenAIRLRewards,
    collect_demonstrations,
    reward_scale,
)
from sb3_lemur.baselines.weight_posterior import BradleyTerryWeightPosterior, select_volume_removal_query
from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.config import ConfigError, LemurConfig
from sb3_lemur.env_util import make_mo_env, make_vec_env
from sb3_lemur.lemur import LEMUR
from sb3_lemur.morld.members import make_member
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.populations import build_morld, member_kwargs
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.query_sampling import UniformQuerySampler
from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.preferences.teachers import Teacher, TeacherPanel
from sb3_lemur.recipes import Recipe
from sb3_lemur.reward_models.oracle import GroundTruthTeacherReward
from sb3_lemur.reward_source import QuietRewardSource
from sb3_lemur.safe_paths import path_under

ARTEFACT_DIR = "moral"  # inside the checkpoint folder
# Seed offsets of the pre-MORL stage's envs and networks, per teacher index.
EXPERT_SEED, GENERATOR_SEED, DEMO_SEED = 1000, 2000, 3000
MAX_SCALE_STATES = 50_000


def _expert_file(name: str) -> str:
    return f"expert_{name}.zip"


def _demo_file(name: str) -> str:
    return f"demos_{name}.npz"


def _generator_file(name: str) -> str:
    return f"generator_{name}.zip"


def _discriminator_file(name: str) -> str:
    return f"discriminator_{name}.pt"


def _model_bytes(model: BaseAlgorithm) -> bytes:
    handle = io.BytesIO()
    model.save(handle)
    return handle.getvalue()


class _ActiveQueryCallback(BaseCallback):
    """Lets MORAL ask its next query as soon as it is due, in the middle of the member's turn."""

    def __init__(self, moral: MORAL):
        super().__init__()
        self.moral = moral
        self.turn_start = 0

    def _on_training_start(self) -> None:
        self.turn_start = self.model.num_timesteps

    def _on_step(self) -> bool:
        population = self.moral.population
        if population is not None:
            self.moral._query_if_due(population.num_timesteps + self.model.num_timesteps - self.turn_start)
        return True


class MoralRewardSource(QuietRewardSource):
    """MORAL's reward source as LEMUR's loop sees it: no preference-trained reward (the frozen AIRL rewards take its
    place once stage 2 is done; until then ``reward`` is None) and the labels of its active queries, one durable dataset
    per teacher. The queries themselves are asked by :class:`MORAL` (volume removal on its weight posterior).

    :param datasets: teacher name -> its dataset
    """

    def __init__(self, datasets: dict[str, PreferenceDataset], obs_dim: int, active_queries: int):
        super().__init__(None)
        self.datasets = datasets
        self.obs_dim = obs_dim
        self.active_queries = active_queries

    def queries_used(self, up_to_step: int | None = None) -> dict[str, int]:
        return {name: len(dataset) for name, dataset in self.datasets.items()}

    def budget_left(self, step: int) -> bool:
        return sum(self.queries_used().values()) < self.active_queries


def moral_source(lemur: Any, panel: TeacherPanel) -> MoralRewardSource:
    """MORAL's source: a dataset per teacher, under ``preferences/<teacher>/``.

    :param lemur: the run
    :param panel: the teachers (all active from step 0)
    """
    obs_space, action_space = lemur.env.observation_space, lemur.env.action_space
    if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
        raise ConfigError(f"MORAL needs a flat Box observation space, {lemur.env_id} has {obs_space}")
    obs_dim = int(obs_space.shape[0])
    action_dim = 1 if isinstance(action_space, spaces.Discrete) else int(np.prod(action_space.shape))
    return MoralRewardSource({
        name: PreferenceDataset.open_or_create(
            path_under(lemur.run_dir, "preferences", name), name, obs_dim, action_dim, lemur.config.segment_length
        )
        for name in panel.names
    }, obs_dim, lemur.config.moral.active_queries)  # fmt: skip


def moral_member_kwargs(config: Any, action_space: Any) -> dict[str, Any]:
    """The stage-3 SAC of Appendix F's MORAL table (policy and Q learning rate, batch size), SB3's default entropy
    target; the rest (gamma, network, train frequency) as LEMUR's members.

    :param config: the run's configuration
    :param action_space: the env's action space
    """
    kwargs = member_kwargs(config, action_space)
    for key in ("critic_learning_rate", "target_entropy_scale", "target_entropy_convention"):
        kwargs.pop(key, None)
    kwargs.update(learning_rate=config.moral.sac_learning_rate, batch_size=config.moral.sac_batch_size)
    return kwargs


def moral_population(lemur: Any) -> MORLDPopulation:
    """One SAC (a MORL/D population of 1, no PSA, no transfer) at the posterior-mean weight.

    :param lemur: the MORAL run (its posterior)
    """
    population = build_morld(lemur, single=True, kwargs=lemur._member_kwargs())
    population.set_weight(0, lemur.posterior.mean())
    return population


# Its reward models have no absorbing state: segments are never padded.
RECIPES = {"moral": Recipe("moral", moral_source, moral_population, section="moral", pads_terminations=False)}


class MORAL(LEMUR):
    """MORAL on LEMUR's pipeline: same explorer, teachers, run directory, checkpoints and ``results.json``.

    Stages:

    0. LEMUR's k-NN pre-training fills the shared buffer.
    1. Per teacher j, an expert SAC on the teacher's ground-truth utility (MORAL assumes demonstrations; the experts
       read ground truth through :class:`GroundTruthTeacherReward`, as the Oracle does), then ``demo_episodes``
       demonstration episodes.
    2. Per teacher, AIRL (:class:`~sb3_lemur.baselines.airl.AdversarialIRL`) against a live generator; its frozen
       ``g_j(s)`` is component j of MORAL's vector reward (:class:`~sb3_lemur.baselines.airl.FrozenAIRLRewards`).
    3. One SAC (a MORL/D population of 1, no PSA, no transfer) on ``w . [g_1, ..., g_m]`` with ``w`` the mean of a
       Bradley-Terry particle posterior (:class:`~sb3_lemur.baselines.weight_posterior.BradleyTerryWeightPosterior`).
       Every ``query_interval`` MORL steps, ``candidate_pairs`` random segment pairs are cut from the shared buffer,
       the volume-removal best one is asked of the next teacher (round robin: the one with the fewest labels), the
       label is stored in that teacher's durable dataset, the posterior is updated and the member's weight set to its
       mean, until ``active_queries`` labels are stored (all teachers together).

    Stages 1 and 2 checkpoint after each expert and each AIRL (SB3 zips of the experts and generators, demonstrations,
    discriminator state dicts, in ``checkpoint/moral/``). On resume the posterior is rebuilt by replaying every stored
    label with the frozen rewards, so a crash loses no label.

    Choices where the papers are silent: each ``g_j`` is divided by its standard deviation over the states its
    generator visited (AIRL rewards have arbitrary scales; this makes ``bt_beta`` and the scalarisation comparable
    across teachers, and a constant factor does not change any teacher's ranking); the posterior is a fixed set of
    Dirichlet(1) particles (fixed per seed); candidate pairs are drawn uniformly over the buffer's valid segments.

    Parameters are :class:`LEMUR`'s; ``algo`` must be ``"moral"`` and every teacher must start at step 0 (experts and
    AIRL rewards are trained before the MORL stage).
    """

    RECIPES = RECIPES

    def __init__(
        self,
        env_id: str,
        config: LemurConfig,
        run_dir: str | os.PathLike,
        seed: int = 0,
        oracle: bool = False,
        teachers: list[Teacher] | None = None,
        log_formats: list[str] | None = None,
        verbose: int = 1,
        algo: str = "moral",
    ):
        if oracle:
            raise ConfigError("MORAL has no oracle variant: run --algo oracle for the ground-truth upper bound")
        late = [t.name for t in config.teachers if t.start_step != 0]
        if late:
            raise ConfigError(
                f"MORAL trains an expert and an AIRL reward per teacher before the MORL stage: teachers {late} must "
                "have start_step 0"
            )
        super().__init__(env_id, config, run_dir, seed, False, teachers, log_formats, verbose, algo)
        if self.ground_truth_weights(0) is None:
            raise ConfigError("MORAL's experts need each teacher's ground-truth weights: use scripted teachers")
        assert isinstance(self.source, MoralRewardSource)
        self.datasets = self.source.datasets
        self.obs_dim = self.source.obs_dim
        moral = config.moral
        self.posterior = BradleyTerryWeightPosterior.from_dirichlet(
            len(self.active), moral.posterior_particles, moral.bt_beta, seed=seed
        )
        self.weight_history: list[tuple[int, list[float]]] = [(0, self.posterior.mean().tolist())]
        self.query_rng = np.random.default_rng(np.random.SeedSequence([seed, 5003]))
        self.query_sampler = UniformQuerySampler(pad_terminations=False)
        self.artefacts: dict[str, bytes] = {}  # checkpoint/moral/<file> -> its bytes
        self.expert_utility: dict[str, float] = {}
        self.airl_stats: dict[str, dict[str, float]] = {}

    # ------------------------------------------------------------------ LEMUR's loop, with MORAL's queries
    def add_teacher(self, teacher: Teacher | str) -> None:
        raise ConfigError("MORAL cannot add a teacher mid-run: its experts and AIRL rewards are trained before the MORL stage")

    def _member_kwargs(self) -> dict[str, Any]:
        return moral_member_kwargs(self.config, self.env.action_space)

    def _feedback_interval(self) -> int:
        return self.config.moral.query_interval

    def learn(
        self, total_timesteps: int | None = None, callback: BaseCallback | None = None, progress_bar: bool = False
    ) -> MORAL:
        """As :meth:`LEMUR.learn`; the active queries are asked during the member's turns, when due."""
        callbacks: list[BaseCallback] = [_ActiveQueryCallback(self)] + ([] if callback is None else [callback])
        super().learn(total_timesteps, CallbackList(callbacks), progress_bar)
        return self

    def _pre_morl_stage(self) -> None:
        """Stages 1 and 2, skipping what a restored checkpoint already holds; a checkpoint after each piece."""
        for index, name in enumerate(self.active):
            if _demo_file(name) not in self.artefacts:
                self._train_expert(index, name)
                self.save()
        for index, name in enumerate(self.active):
            if _discriminator_file(name) not in self.artefacts:
                self._train_airl(index, name)
                self.save()
        self.reward = self._frozen_reward()

    def _due_events(self) -> None:
        super()._due_events()
        assert self.population is not None
        mean = self.posterior.mean()
        if not np.allclose(self.population.weights[0], mean):
            self.population.set_weight(0, mean)  # e.g. labels stored after the checkpoint a run resumed from

    def _feedback(self, names: list[str], step: int) -> None:
        """One volume-removal query, asked of the teacher among ``names`` with the fewest labels (round robin).

        :param names: teachers that may be asked
        :param step: the MORL step
        """
        assert self.population is not None and isinstance(self.reward, FrozenAIRLRewards)
        name = min(names, key=lambda n: (len(self.datasets[n]), names.index(n)))
        first, second = self.query_sampler.sample_pairs(
            self.buffer, self.config.moral.candidate_pairs, self.config.segment_length, self.query_rng
        )
        phi0, phi1 = self.reward.segment_features(first), self.reward.segment_features(second)
        chosen = np.array([select_volume_removal_query(self.posterior, phi0, phi1)])
        labels = self.teacher(name).label(first[chosen], second[chosen], step)
        if self.datasets[name].append(first[chosen], second[chosen], labels, step) > 0:
            self.posterior.update(phi0[chosen], phi1[chosen], labels)
            mean = self.posterior.mean()
            self.population.set_weight(0, mean)
            self.weight_history.append((int(step), mean.tolist()))
        self.sessions += 1
        self.last_feedback_step = step

    def _query_if_due(self, step: int) -> None:
        """Ask a query if ``query_interval`` MORL steps passed since the last one and labels are left.

        :param step: the current MORL step
        """
        if step - (self.last_feedback_step or 0) < self._feedback_interval() or not isinstance(self.reward, FrozenAIRLRewards):
            return
        if self._budget_left() and self._segments_available():
            self._feedback(list(self.active), step)

    # ------------------------------------------------------------------ stages 1 and 2
    def _stage_logger(self, model: BaseAlgorithm, name: str) -> None:
        """Log an expert's or a generator's SB3 training keys to ``run_dir/moral/<name>/`` (CSV, TensorBoard)."""
        formats = [f for f in self.log_formats if f != "stdout"]
        model.set_logger(configure(str(path_under(self.run_dir, ARTEFACT_DIR, name)), formats))

    def _off_policy_kwargs(self, net_arch: list[int]) -> dict[str, Any]:
        return dict(
            replay_buffer_class=RelabelingReplayBuffer, gamma=self.config.member.gamma,
            policy_kwargs=dict(net_arch=list(net_arch)), device=self.config.device, verbose=0,
        )  # fmt: skip

    def _train_expert(self, index: int, name: str) -> None:
        """Train teacher ``name``'s expert on its ground-truth utility and record its demonstrations."""
        config, moral = self.config, self.config.moral
        seed = self.seed + EXPERT_SEED + index
        env = make_vec_env(self.env_id, config.n_envs, seed=seed, env_kwargs=config.env_kwargs)
        expert = make_member(
            env, buffer_size=min(moral.expert_buffer_size, moral.expert_steps), learning_rate=moral.expert_learning_rate,
            batch_size=moral.expert_batch_size, tau=moral.expert_tau, ent_coef=moral.expert_ent_coef,
            learning_starts=moral.expert_learning_starts, seed=seed, **self._off_policy_kwargs(moral.expert_net_arch),
        )  # fmt: skip
        truth = self.ground_truth_weights(0)
        assert truth is not None and isinstance(expert.replay_buffer, RelabelingReplayBuffer)
        # The Oracle's path to the ground truth, with a one-hot weight on this teacher's utility.
        expert.replay_buffer.set_reward_function(GroundTruthTeacherReward(truth))
        expert.replay_buffer.weight = np.eye(len(truth))[index]
        self._stage_logger(expert, f"expert_{name}")
        expert.learn(moral.expert_steps)
        demo_env = make_mo_env(self.env_id, **config.env_kwargs)
        demos, native_returns = collect_demonstrations(
            expert, demo_env, moral.demo_episodes, seed=self.seed + DEMO_SEED + index,
            deterministic=moral.demo_deterministic,
        )  # fmt: skip
        env.close()
        demo_env.close()
        self.expert_utility[name] = float(np.mean(native_returns @ truth[index]))  # reporting only
        self.artefacts[_expert_file(name)] = _model_bytes(expert)
        self.artefacts[_demo_file(name)] = demos.to_bytes()
        if self.verbose:
            print(f"MORAL: expert {name!r} trained ({moral.expert_steps} steps), utility {self.expert_utility[name]:.3f}")

    def _train_airl(self, index: int, name: str) -> None:
        """Adversarial IRL on teacher ``name``'s demonstrations; store the discriminator and its reward scale."""
        config, moral = self.config, self.config.moral
        seed = self.seed + GENERATOR_SEED + index
        env = make_vec_env(self.env_id, config.n_envs, seed=seed, env_kwargs=config.env_kwargs)
        generator: OffPolicyAlgorithm = make_member(
            env, buffer_size=min(moral.airl_generator_buffer, moral.airl_generator_steps),
            learning_rate=moral.expert_learning_rate, batch_size=moral.airl_generator_batch, tau=moral.expert_tau,
            learning_starts=moral.airl_generator_learning_starts, seed=seed,
            **self._off_policy_kwargs(moral.airl_generator_net_arch),
        )  # fmt: skip
        airl = AdversarialIRL(
            generator, Demonstrations.from_bytes(self.artefacts[_demo_file(name)]), hidden=moral.airl_hidden,
            gamma=config.member.gamma, disc_update_interval=moral.airl_disc_update_interval,
            disc_epochs=moral.airl_disc_epochs, disc_batch_size=moral.airl_disc_batch,
            learning_rate=moral.airl_learning_rate, seed=seed,
        )  # fmt: skip
        self._stage_logger(generator, f"generator_{name}")
        airl.learn(moral.airl_generator_steps)
        env.close()
        buffer = airl.buffer
        visited = buffer.observations[: buffer.size()].reshape(-1, self.obs_dim)
        if len(visited) > MAX_SCALE_STATES:
            visited = visited[np.random.default_rng(seed).choice(len(visited), MAX_SCALE_STATES, replace=False)]
        discriminator = airl.discriminator.cpu()
        handle = io.BytesIO()
        th.save({"state_dict": discriminator.state_dict(), "obs_dim": discriminator.obs_dim, "hidden": discriminator.hidden,
                 "gamma": discriminator.gamma, "scale": reward_scale(discriminator, visited)}, handle)  # fmt: skip
        self.artefacts[_discriminator_file(name)] = handle.getvalue()
        self.artefacts[_generator_file(name)] = _model_bytes(generator)
        last = airl.history[-1] if airl.history else None
        self.airl_stats[name] = {} if last is None else {
            "loss": last.loss, "expert_accuracy": last.expert_accuracy, "generator_accuracy": last.generator_accuracy,
        }  # fmt: skip
        if self.verbose:
            print(f"MORAL: AIRL reward of {name!r} trained ({moral.airl_generator_steps} steps), {self.airl_stats[name]}")

    def _frozen_reward(self) -> FrozenAIRLRewards:
        """MORAL's vector reward from the stored discriminators, in teacher order."""
        discriminators, scales = [], []
        for name in self.active:
            saved = th.load(io.BytesIO(self.artefacts[_discriminator_file(name)]), map_location="cpu", weights_only=True)
            discriminator = AIRLDiscriminator(saved["obs_dim"], saved["hidden"], saved["gamma"])
            discriminator.load_state_dict(saved["state_dict"])
            discriminators.append(discriminator)
            scales.append(float(saved["scale"]))
        return FrozenAIRLRewards.from_discriminators(discriminators, scales)

    def _stage_two_done(self) -> bool:
        return all(_discriminator_file(name) in self.artefacts for name in self.active)

    # ------------------------------------------------------------------ the posterior from the stored labels
    def _replay_labels(self) -> None:
        """Rebuild the posterior and its history from every stored label, in the order they were answered."""
        assert isinstance(self.reward, FrozenAIRLRewards)
        moral = self.config.moral
        self.posterior = BradleyTerryWeightPosterior.from_dirichlet(
            len(self.active), moral.posterior_particles, moral.bt_beta, seed=self.seed
        )
        self.weight_history = [(0, self.posterior.mean().tolist())]
        records = []
        for order, name in enumerate(self.active):
            dataset = self.datasets[name]
            if len(dataset) == 0:
                continue
            first = SegmentBatch(dataset.observations0, dataset.actions0, dataset.next_observations0)
            second = SegmentBatch(dataset.observations1, dataset.actions1, dataset.next_observations1)
            phi0, phi1 = self.reward.segment_features(first), self.reward.segment_features(second)
            for i in range(len(dataset)):
                records.append((int(dataset.steps[i]), order, i, phi0[i], phi1[i], float(dataset.labels[i])))
        for step, _, _, phi0, phi1, label in sorted(records, key=lambda r: r[:3]):
            self.posterior.update(phi0[None], phi1[None], np.array([label]))
            self.weight_history.append((step, self.posterior.mean().tolist()))
        if records:
            self.last_feedback_step = max(self.last_feedback_step or 0, max(r[0] for r in records))

    # ------------------------------------------------------------------ checkpoints
    def _extra_state(self) -> dict[str, Any]:
        return {
            "artefacts": sorted(self.artefacts),
            "expert_utility": self.expert_utility,
            "airl_stats": self.airl_stats,
            "query_rng": self.query_rng.bit_generator.state,
        }

    def _save_extra(self, directory: Path) -> None:
        folder = directory / ARTEFACT_DIR
        folder.mkdir(parents=True, exist_ok=True)
        for file, data in self.artefacts.items():
            (folder / file).write_bytes(data)

    def _restore_extra(self, state: dict[str, Any], checkpoint: Path) -> None:
        folder = checkpoint / ARTEFACT_DIR
        self.artefacts = {file: (folder / file).read_bytes() for file in state.get("artefacts", [])}
        self.expert_utility = dict(state.get("expert_utility", {}))
        self.airl_stats = dict(state.get("airl_stats", {}))
        if state.get("query_rng") is not None:
            self.query_rng.bit_generator.state = state["query_rng"]
        if self._stage_two_done():
            self.reward = self._frozen_reward()
            self._replay_labels()

    # ------------------------------------------------------------------ logging and results
    def _log_extras(self, logger: Any) -> None:
        super()._log_extras(logger)
        for name, value in zip(self.active, self.posterior.mean()):
            logger.record(f"moral/weight_{name}", float(value))
        logger.record("moral/posterior_ess", self.posterior.effective_sample_size())
        logger.record("moral/queries", sum(self.queries_used().values()))

    def _extra_results(self) -> dict[str, Any]:
        return {
            "moral_weights": self.posterior.mean().tolist(),
            "moral_weight_history": [[step, mean] for step, mean in self.weight_history],
            "moral_expert_utility": dict(self.expert_utility),
            "moral_airl": dict(self.airl_stats),
        }


__all__ = ["MORAL", "RECIPES", "MoralRewardSource", "moral_member_kwargs", "moral_population", "moral_source"]

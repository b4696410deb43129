"""MORAL (Peschl et al., AAMAS 2022) as the LEMUR paper runs it: experts, AIRL per teacher, an active BT weight
posterior, one SAC on the posterior-mean scalarisation of the frozen AIRL rewards."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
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
from sb3_lemur.config import ConfigError
from sb3_lemur.env_util import make_mo_env, make_vec_env
from sb3_lemur.morld.members import make_member
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.query_sampling import UniformQuerySampler
from sb3_lemur.preferences.segments import SegmentBatch
from sb3_lemur.preferences.teachers import TeacherPanel
from sb3_lemur.recipes import Recipe, RunPart, build_morld, member_kwargs
from sb3_lemur.reward_models.oracle import GroundTruthTeacherReward
from sb3_lemur.reward_source import QuietRewardSource
from sb3_lemur.run_context import RunContext
from sb3_lemur.runner import Runner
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
    """Lets MORAL ask its next query as soon as it is due, in the middle of the member's turn.

    :param run: the MORAL run
    :param queries: its :class:`ActiveQueries`
    """

    def __init__(self, run: RunContext, queries: ActiveQueries):
        super().__init__()
        self.run = run
        self.queries = queries
        self.turn_start = 0

    def _on_training_start(self) -> None:
        self.turn_start = self.model.num_timesteps

    def _on_step(self) -> bool:
        population = self.run.population
        if population is not None:
            self.queries.query_if_due(self.run, population.num_timesteps + self.model.num_timesteps - self.turn_start)
        return True


class MoralRewardSource(QuietRewardSource):
    """MORAL's reward source as LEMUR's loop sees it: no preference-trained reward (the frozen AIRL rewards take its
    place once stage 2 is done; until then ``reward`` is None) and the labels of its active queries, one durable dataset
    per teacher. The queries themselves are asked by :class:`ActiveQueries` (volume removal on its weight posterior).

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


def moral_source(lemur: RunContext, panel: TeacherPanel) -> MoralRewardSource:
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


def moral_population(lemur: RunContext) -> MORLDPopulation:
    """One SAC (a MORL/D population of 1, no PSA, no transfer) at the posterior-mean weight.

    :param lemur: the MORAL run (its :class:`ActiveQueries` posterior)
    """
    population = build_morld(lemur, single=True, kwargs=lemur.member_kwargs())
    population.set_weight(0, lemur.part(ActiveQueries).posterior.mean())
    return population


def moral_feedback_interval(config: Any) -> int:
    """MORAL's MORL steps between two active queries (``moral.query_interval``).

    :param config: the run's configuration
    """
    return int(config.moral.query_interval)


class MoralStages(RunPart):
    """MORAL's stages 1 and 2, between LEMUR's pre-training and the MORL stage.

    1. Per teacher j, an expert SAC on the teacher's ground-truth utility (MORAL assumes demonstrations; the experts
       read ground truth through :class:`GroundTruthTeacherReward`, as the Oracle does), then ``demo_episodes``
       demonstration episodes.
    2. Per teacher, AIRL (:class:`~sb3_lemur.baselines.airl.AdversarialIRL`) against a live generator; its frozen
       ``g_j(s)`` is component j of MORAL's vector reward (:class:`~sb3_lemur.baselines.airl.FrozenAIRLRewards`), which
       becomes the reward source's.

    The run checkpoints after each expert and each AIRL (SB3 zips of the experts and generators, demonstrations,
    discriminator state dicts, in ``checkpoint/moral/``); a resumed run redoes only the unfinished piece. Each ``g_j`` is
    divided by its standard deviation over the states its generator visited (AIRL rewards have arbitrary scales; this
    makes ``bt_beta`` and the scalarisation comparable across teachers, and a constant factor does not change any
    teacher's ranking).

    :param run: the MORAL run
    :raises ConfigError: when a teacher has no ground-truth weights (a person)
    """

    def __init__(self, run: RunContext):
        if run.ground_truth_weights(0) is None:
            raise ConfigError("MORAL's experts need each teacher's ground-truth weights: use scripted teachers")
        assert isinstance(run.source, MoralRewardSource)
        self.obs_dim: int = run.source.obs_dim
        self.artefacts: dict[str, bytes] = {}  # checkpoint/moral/<file> -> its bytes
        self.expert_utility: dict[str, float] = {}
        self.airl_stats: dict[str, dict[str, float]] = {}

    def pre_morl(self, run: RunContext) -> None:
        """Stages 1 and 2, skipping what a restored checkpoint already holds; a checkpoint after each piece."""
        for index, name in enumerate(run.active):
            if _demo_file(name) not in self.artefacts:
                self._train_expert(run, index, name)
                run.save()
        for index, name in enumerate(run.active):
            if _discriminator_file(name) not in self.artefacts:
                self._train_airl(run, index, name)
                run.save()
        run.reward = self.frozen_reward(run.active)

    # ------------------------------------------------------------------ stages 1 and 2
    @staticmethod
    def _stage_logger(run: RunContext, model: BaseAlgorithm, name: str) -> None:
        """Log an expert's or a generator's SB3 training keys to ``run_dir/moral/<name>/`` (CSV, TensorBoard)."""
        formats = [f for f in run.log_formats if f != "stdout"]
        model.set_logger(configure(str(path_under(run.run_dir, ARTEFACT_DIR, name)), formats))

    @staticmethod
    def _off_policy_kwargs(config: Any, net_arch: list[int]) -> dict[str, Any]:
        return dict(
            replay_buffer_class=RelabelingReplayBuffer, gamma=config.member.gamma,
            policy_kwargs=dict(net_arch=list(net_arch)), device=config.device, verbose=0,
        )  # fmt: skip

    def _train_expert(self, run: RunContext, index: int, name: str) -> None:
        """Train teacher ``name``'s expert on its ground-truth utility and record its demonstrations."""
        config, moral = run.config, run.config.moral
        seed = run.seed + EXPERT_SEED + index
        env = make_vec_env(run.env_id, config.n_envs, seed=seed, env_kwargs=config.env_kwargs)
        expert = make_member(
            env, buffer_size=min(moral.expert_buffer_size, moral.expert_steps), learning_rate=moral.expert_learning_rate,
            batch_size=moral.expert_batch_size, tau=moral.expert_tau, ent_coef=moral.expert_ent_coef,
            learning_starts=moral.expert_learning_starts, seed=seed,
            **self._off_policy_kwargs(config, moral.expert_net_arch),
        )  # fmt: skip
        truth = run.ground_truth_weights(0)
        assert truth is not None and isinstance(expert.replay_buffer, RelabelingReplayBuffer)
        # The Oracle's path to the ground truth, with a one-hot weight on this teacher's utility.
        expert.replay_buffer.set_reward_function(GroundTruthTeacherReward(truth))
        expert.replay_buffer.weight = np.eye(len(truth))[index]
        self._stage_logger(run, expert, f"expert_{name}")
        expert.learn(moral.expert_steps)
        demo_env = make_mo_env(run.env_id, **config.env_kwargs)
        demos, native_returns = collect_demonstrations(
            expert, demo_env, moral.demo_episodes, seed=run.seed + DEMO_SEED + index,
            deterministic=moral.demo_deterministic,
        )  # fmt: skip
        env.close()
        demo_env.close()
        self.expert_utility[name] = float(np.mean(native_returns @ truth[index]))  # reporting only
        self.artefacts[_expert_file(name)] = _model_bytes(expert)
        self.artefacts[_demo_file(name)] = demos.to_bytes()
        if run.verbose:
            print(f"MORAL: expert {name!r} trained ({moral.expert_steps} steps), utility {self.expert_utility[name]:.3f}")

    def _train_airl(self, run: RunContext, index: int, name: str) -> None:
        """Adversarial IRL on teacher ``name``'s demonstrations; store the discriminator and its reward scale."""
        config, moral = run.config, run.config.moral
        seed = run.seed + GENERATOR_SEED + index
        env = make_vec_env(run.env_id, config.n_envs, seed=seed, env_kwargs=config.env_kwargs)
        generator: OffPolicyAlgorithm = make_member(
            env, buffer_size=min(moral.airl_generator_buffer, moral.airl_generator_steps),
            learning_rate=moral.expert_learning_rate, batch_size=moral.airl_generator_batch, tau=moral.expert_tau,
            learning_starts=moral.airl_generator_learning_starts, seed=seed,
            **self._off_policy_kwargs(config, moral.airl_generator_net_arch),
        )  # fmt: skip
        airl = AdversarialIRL(
            generator, Demonstrations.from_bytes(self.artefacts[_demo_file(name)]), hidden=moral.airl_hidden,
            gamma=config.member.gamma, disc_update_interval=moral.airl_disc_update_interval,
            disc_epochs=moral.airl_disc_epochs, disc_batch_size=moral.airl_disc_batch,
            learning_rate=moral.airl_learning_rate, seed=seed,
        )  # fmt: skip
        self._stage_logger(run, generator, f"generator_{name}")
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
        if run.verbose:
            print(f"MORAL: AIRL reward of {name!r} trained ({moral.airl_generator_steps} steps), {self.airl_stats[name]}")

    def frozen_reward(self, names: list[str]) -> FrozenAIRLRewards:
        """MORAL's vector reward from the stored discriminators, in teacher order.

        :param names: the teachers
        """
        discriminators, scales = [], []
        for name in names:
            saved = th.load(io.BytesIO(self.artefacts[_discriminator_file(name)]), map_location="cpu", weights_only=True)
            discriminator = AIRLDiscriminator(saved["obs_dim"], saved["hidden"], saved["gamma"])
            discriminator.load_state_dict(saved["state_dict"])
            discriminators.append(discriminator)
            scales.append(float(saved["scale"]))
        return FrozenAIRLRewards.from_discriminators(discriminators, scales)

    def done(self, names: list[str]) -> bool:
        """Whether stage 2 is done for every teacher.

        :param names: the teachers
        """
        return all(_discriminator_file(name) in self.artefacts for name in names)

    # ------------------------------------------------------------------ checkpoints and results
    def state(self) -> dict[str, Any]:
        return {"artefacts": sorted(self.artefacts), "expert_utility": self.expert_utility, "airl_stats": self.airl_stats}

    def save(self, directory: Path) -> None:
        folder = directory / ARTEFACT_DIR
        folder.mkdir(parents=True, exist_ok=True)
        for file, data in self.artefacts.items():
            (folder / file).write_bytes(data)

    def restore(self, run: RunContext, state: dict[str, Any], checkpoint: Path) -> None:
        folder = checkpoint / ARTEFACT_DIR
        self.artefacts = {file: (folder / file).read_bytes() for file in state.get("artefacts", [])}
        self.expert_utility = dict(state.get("expert_utility", {}))
        self.airl_stats = dict(state.get("airl_stats", {}))
        if self.done(run.active):
            run.reward = self.frozen_reward(run.active)

    def results(self, run: RunContext) -> dict[str, Any]:
        return {"moral_expert_utility": dict(self.expert_utility), "moral_airl": dict(self.airl_stats)}


class ActiveQueries(RunPart):
    """MORAL's stage 3 feedback: a Bradley-Terry particle posterior over the weight of one SAC on ``w . [g_1, ..., g_m]``
    (:class:`~sb3_lemur.baselines.weight_posterior.BradleyTerryWeightPosterior`), the member's weight its mean.

    Every ``query_interval`` MORL steps (the run's feedback interval, checked at every env step of a turn),
    ``candidate_pairs`` random segment pairs are cut from the shared buffer, the volume-removal best one is asked of the
    next teacher (round robin: the one with the fewest labels), the label is stored in that teacher's durable dataset,
    the posterior is updated and the member's weight set to its mean, until ``active_queries`` labels are stored (all
    teachers together). On resume the posterior is rebuilt by replaying every stored label with the frozen rewards, so
    a crash loses no label. The posterior is a fixed set of Dirichlet(1) particles (fixed per seed); candidate pairs
    are drawn uniformly over the buffer's valid segments.

    :param run: the MORAL run (its :class:`MoralRewardSource` datasets)
    """

    def __init__(self, run: RunContext):
        assert isinstance(run.source, MoralRewardSource)
        self.datasets = run.source.datasets
        self.posterior = self._prior(run)
        self.weight_history: list[tuple[int, list[float]]] = [(0, self.posterior.mean().tolist())]
        self.query_rng = np.random.default_rng(np.random.SeedSequence([run.seed, 5003]))
        self.query_sampler = UniformQuerySampler(pad_terminations=False)

    @staticmethod
    def _prior(run: RunContext) -> BradleyTerryWeightPosterior:
        moral = run.config.moral
        return BradleyTerryWeightPosterior.from_dirichlet(
            len(run.active), moral.posterior_particles, moral.bt_beta, seed=run.seed
        )

    def turn_callbacks(self, run: RunContext) -> list[BaseCallback]:
        return [_ActiveQueryCallback(run, self)]

    def between_turns(self, run: RunContext) -> None:
        mean = self.posterior.mean()
        assert run.population is not None  # between two MORL turns
        if not np.allclose(run.population.weights[0], mean):
            run.population.set_weight(0, mean)  # e.g. labels stored after the checkpoint a run resumed from

    def query_if_due(self, run: RunContext, step: int) -> None:
        """Ask a query if ``query_interval`` MORL steps passed since the last one and labels are left.

        :param run: the run
        :param step: the current MORL step
        """
        if step - (run.last_feedback_step or 0) < run.schedule.interval or not isinstance(run.reward, FrozenAIRLRewards):
            return
        if run.budget_left() and run.segments_available():
            self.ask(run, list(run.active), step)

    def ask(self, run: RunContext, names: list[str], step: int) -> None:
        """One volume-removal query, asked of the teacher among ``names`` with the fewest labels (round robin).

        :param run: the run
        :param names: teachers that may be asked
        :param step: the MORL step
        """
        reward = run.reward
        assert run.population is not None and isinstance(reward, FrozenAIRLRewards)
        name = min(names, key=lambda n: (len(self.datasets[n]), names.index(n)))
        first, second = self.query_sampler.sample_pairs(
            run.buffer, run.config.moral.candidate_pairs, run.config.segment_length, self.query_rng
        )
        phi0, phi1 = reward.segment_features(first), reward.segment_features(second)
        chosen = np.array([select_volume_removal_query(self.posterior, phi0, phi1)])
        labels = run.teacher(name).label(first[chosen], second[chosen], step)
        if self.datasets[name].append(first[chosen], second[chosen], labels, step) > 0:
            self.posterior.update(phi0[chosen], phi1[chosen], labels)
            mean = self.posterior.mean()
            run.population.set_weight(0, mean)
            self.weight_history.append((int(step), mean.tolist()))
        run.schedule.record_session(step)

    def replay_labels(self, run: RunContext) -> None:
        """Rebuild the posterior and its history from every stored label, in the order they were answered.

        :param run: the run (its frozen rewards)
        """
        reward = run.reward
        assert isinstance(reward, FrozenAIRLRewards)
        self.posterior = self._prior(run)
        self.weight_history = [(0, self.posterior.mean().tolist())]
        records = []
        for order, name in enumerate(run.active):
            dataset = self.datasets[name]
            if len(dataset) == 0:
                continue
            first = SegmentBatch(dataset.observations0, dataset.actions0, dataset.next_observations0)
            second = SegmentBatch(dataset.observations1, dataset.actions1, dataset.next_observations1)
            phi0, phi1 = reward.segment_features(first), reward.segment_features(second)
            for i in range(len(dataset)):
                records.append((int(dataset.steps[i]), order, i, phi0[i], phi1[i], float(dataset.labels[i])))
        for step, _, _, phi0, phi1, label in sorted(records, key=lambda r: r[:3]):
            self.posterior.update(phi0[None], phi1[None], np.array([label]))
            self.weight_history.append((step, self.posterior.mean().tolist()))
        if records:
            run.last_feedback_step = max(run.last_feedback_step or 0, max(r[0] for r in records))

    # ------------------------------------------------------------------ checkpoints, logs and results
    def state(self) -> dict[str, Any]:
        return {"query_rng": self.query_rng.bit_generator.state}

    def restore(self, run: RunContext, state: dict[str, Any], checkpoint: Path) -> None:
        if state.get("query_rng") is not None:
            self.query_rng.bit_generator.state = state["query_rng"]
        if isinstance(run.reward, FrozenAIRLRewards):  # stage 2 was done (MoralStages restored the rewards)
            self.replay_labels(run)

    def log(self, run: RunContext, logger: Any) -> None:
        for name, value in zip(run.active, self.posterior.mean()):
            logger.record(f"moral/weight_{name}", float(value))
        logger.record("moral/posterior_ess", self.posterior.effective_sample_size())
        logger.record("moral/queries", sum(run.queries_used().values()))

    def results(self, run: RunContext) -> dict[str, Any]:
        return {
            "moral_weights": self.posterior.mean().tolist(),
            "moral_weight_history": [[step, mean] for step, mean in self.weight_history],
        }


# Its reward models have no absorbing state: segments are never padded.
RECIPES = {
    "moral": Recipe(
        "moral", moral_source, moral_population, section="moral", pads_terminations=False,
        parts=(MoralStages, ActiveQueries), member_kwargs=moral_member_kwargs, feedback_interval=moral_feedback_interval,
        fixed_teachers="MORAL trains an expert and an AIRL reward per teacher before the MORL stage",
    )
}  # fmt: skip


class MORAL(Runner):
    """MORAL on LEMUR's pipeline (``--algo moral``): LEMUR's loop over the parts of :data:`RECIPES` (the name
    ``load_run`` restores MORAL runs as; it overrides nothing). Same explorer, teachers, run directory, checkpoints and
    ``results.json`` as LEMUR.

    Stages: 0. LEMUR's k-NN pre-training fills the shared buffer; 1 and 2. :class:`MoralStages` (an expert and an AIRL
    reward per teacher); 3. one SAC (a MORL/D population of 1, no PSA, no transfer; Appendix F's SAC settings,
    :func:`moral_member_kwargs`) on the frozen AIRL rewards, weighted by the posterior mean of :class:`ActiveQueries`.

    Parameters are :class:`LEMUR`'s; ``algo`` must be ``"moral"`` and every teacher must start at step 0 (experts and
    AIRL rewards are trained before the MORL stage).
    """

    RECIPES = RECIPES

    @property
    def posterior(self) -> BradleyTerryWeightPosterior:
        """The weight posterior (:class:`ActiveQueries`)."""
        return self.part(ActiveQueries).posterior

    @property
    def weight_history(self) -> list[tuple[int, list[float]]]:
        """(MORL step, posterior mean) after each stored label, from step 0."""
        return self.part(ActiveQueries).weight_history


__all__ = [
    "MORAL", "RECIPES", "ActiveQueries", "MoralRewardSource", "MoralStages", "moral_feedback_interval",
    "moral_member_kwargs", "moral_population", "moral_source",
]  # fmt: skip

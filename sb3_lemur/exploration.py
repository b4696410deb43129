"""Unsupervised pre-training (PEBBLE-style): the k-NN state-entropy reward and the SAC explorer that fills the buffer."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.env_util import make_vec_env
from sb3_lemur.morld.members import make_member
from sb3_lemur.reward_models.base import TransitionReward

DEFAULT_K = 5
DEFAULT_MAX_REFERENCE = 10_000
DEFAULT_CHUNK_SIZE = 4096  # 256 x 4096 floats (4 MB) stay in cache: faster than larger blocks on CPU
LOG_OFFSET = 1.0  # c in log(c + distance), as APT / URLB: keeps the reward finite and >= 0 for distances >= 0
EXPLORER_BATCH_SIZE = 128  # the paper's explorer batch size (Table "Exploration (Stage 0)")
EXPLORER_LEARNING_RATE = 3e-4  # the paper's explorer policy / Q learning rate


def knn_distances(
    queries: th.Tensor, reference: th.Tensor, k: int = DEFAULT_K, chunk_size: int = DEFAULT_CHUNK_SIZE
) -> th.Tensor:
    """Euclidean distance from each query to its k-th nearest neighbour in ``reference``, the query itself excluded.

    A neighbour at distance exactly 0 is taken to be the query itself and one such neighbour is skipped. When the
    queries are rows of ``reference`` (a batch sampled from the buffer scored against the whole buffer), this is the
    (k+1)-th smallest distance, as PEBBLE's ``kthvalue(k + 1)``; a query that is not in ``reference`` gets its k-th.
    Exact duplicates beyond the first still count as neighbours at distance 0.

    The reference is scanned in chunks of ``chunk_size`` rows, keeping a running top-(k+1), so memory stays at
    ``N * chunk_size`` floats whatever the reference size. Candidates are selected with ``topk`` on
    ``|r|^2 - 2 q.r`` (one ``addmm`` per chunk: the matrix-product path of ``torch.cdist`` without its per-entry
    ``|q|^2``, clamp and root, 5-10% faster on CPU), then the candidates' distances are recomputed exactly from
    differences, which makes the self match exactly 0.

    :param queries: (N, D) states to score
    :param reference: (M, D) particle states, M >= 1
    :param k: which neighbour (k >= 1); with fewer than k other particles, the farthest one is used
    :param chunk_size: reference rows per distance block
    :return: (N,) float32 distances on the queries' device
    """
    if k < 1:
        raise ValueError(f"k={k} must be >= 1")
    if chunk_size < 1:
        raise ValueError(f"chunk_size={chunk_size} must be >= 1")
    n_reference = reference.shape[0]
    if n_reference == 0:
        raise ValueError("the reference set is empty: add states to the buffer before computing k-NN rewards")
    queries = queries.reshape(queries.shape[0], -1).to(th.float32)
    # Centring on the batch mean shrinks the norms, hence the float32 cancellation error of |r|^2 - 2 q.r.
    centre = queries.mean(dim=0, keepdim=True)
    centred = queries - centre
    n_candidates = min(k + 1, n_reference)
    best_scores: th.Tensor | None = None
    best_indices: th.Tensor | None = None
    for start in range(0, n_reference, chunk_size):
        chunk = reference[start : start + chunk_size].reshape(-1, queries.shape[1]).to(queries.device, th.float32) - centre
        # |q - r|^2 - |q|^2: the same order along each row as the distance, at the cost of one matrix product.
        scores = th.addmm((chunk * chunk).sum(dim=1)[None, :], centred, chunk.T, alpha=-2.0)
        values, indices = scores.topk(min(n_candidates, chunk.shape[0]), dim=1, largest=False, sorted=False)
        indices = indices + start
        if best_scores is not None and best_indices is not None:
            values, indices = th.cat([best_scores, values], dim=1), th.cat([best_indices, indices], dim=1)
            values, keep = values.topk(min(n_candidates, values.shape[1]), dim=1, largest=False, sorted=False)
            indices = indices.gather(1, keep)
        best_scores, best_indices = values, indices
    assert best_indices is not None
    neighbours = reference[best_indices.reshape(-1).to(reference.device)].reshape(queries.shape[0], n_candidates, -1)
    exact = (queries[:, None, :] - neighbours.to(queries.device, th.float32)).norm(dim=-1)
    exact = exact.sort(dim=1).values
    is_self = exact[:, 0] == 0.0
    column = th.where(is_self, min(k, n_candidates - 1), min(k - 1, n_candidates - 1))
    return exact.gather(1, column[:, None]).squeeze(1)


class KNNStateEntropyReward(TransitionReward):
    """The particle-based k-NN state-entropy intrinsic reward of LEMUR's pre-training (PEBBLE, after APS / APT).

    A transition ``(s, a, s')`` is rewarded with the distance from ``s'`` to its k-th nearest neighbour among the
    states stored in ``buffer`` (its ``next_observations``, so a sampled ``s'`` is itself a particle and is excluded):
    the reward is high where the buffer is sparse, and maximising it maximises a particle estimate of the state
    entropy. PEBBLE's reference code scores the sampled observation ``s``; scoring ``s'`` (as APT does) rewards the
    state the action actually reaches, and the two differ by one step.

    - ``normalize``: divide by a running std of the distances, updated with every batch (PEBBLE's
      ``normalize_state_entropy``; no centring, so the reward stays non-negative).
    - ``log_distance``: ``log(c + x)`` of the (normalised) distance ``x``, the paper's ``log ||s - s^k||`` made finite
      as in APT / URLB with ``c = log_offset`` (1.0 by default).

    Cost is bounded as the buffer grows. While the buffer holds at most ``max_reference`` states, the search is exact
    (chunked over the whole buffer). Beyond that, each call draws a fresh uniform subset of ``max_reference`` distinct
    states (O(max_reference) sampling from a seeded generator) and searches it. Against a subset of M of the N states,
    the k-th neighbour lies about where the (k N / M)-th would lie in the whole buffer: distances are larger by
    roughly ``(N / M) ** (1 / D)`` and the density estimate is smoother. The scale factor is common to the batch and is
    largely removed by ``normalize``; the smoothing is the price of bounded cost. A fresh subset per call keeps the
    reference current (new states enter at once) and makes the subset noise independent across batches, at an
    O(max_reference) sampling cost that is small next to the distance computation. The reward changes as the buffer
    grows, so it is not cacheable; it never reads the native rewards.

    :param buffer: the buffer whose stored states are the particles (usually the one that samples with this reward)
    :param k: which nearest neighbour (PEBBLE and the paper: 5)
    :param normalize: divide by the running std of the distances
    :param log_distance: return ``log(log_offset + x)`` instead of ``x``
    :param log_offset: c in ``log(c + x)``
    :param max_reference: largest reference set; None always searches the whole buffer exactly
    :param chunk_size: reference rows per distance block (memory: batch size x chunk size floats)
    :param seed: seed of the subset generator
    """

    uses_ground_truth = False
    cacheable = False
    depends_on_weight = False

    def __init__(
        self,
        buffer: ReplayBuffer,
        k: int = DEFAULT_K,
        normalize: bool = True,
        log_distance: bool = False,
        log_offset: float = LOG_OFFSET,
        max_reference: int | None = DEFAULT_MAX_REFERENCE,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        seed: int | None = None,
    ):
        super().__init__()
        if k < 1:
            raise ValueError(f"k={k} must be >= 1 (PEBBLE uses k=5)")
        if max_reference is not None and max_reference <= k:
            raise ValueError(f"max_reference={max_reference} must exceed k={k}: use e.g. max_reference=10_000, or None")
        if chunk_size < 1:
            raise ValueError(f"chunk_size={chunk_size} must be >= 1")
        if log_distance and log_offset <= 0:
            raise ValueError(f"log_offset={log_offset} must be > 0 so that log(c + distance) is finite: use 1.0")
        self.buffer = buffer
        self.k = k
        self.normalize = normalize
        self.log_distance = log_distance
        self.log_offset = float(log_offset)
        self.max_reference = max_reference
        self.chunk_size = chunk_size
        self.rng = np.random.default_rng(seed)
        self.stats = RunningMeanStd(shape=())
        self.last_reference_size = 0  # states searched by the latest call
        self.distance_evaluations = 0  # query-reference pairs over all calls

    @property
    def reward_dim(self) -> int:
        return 1

    def n_states(self) -> int:
        """Number of states stored in the buffer (over all env columns)."""
        return self.buffer.size() * self.buffer.n_envs

    def reference_states(self) -> th.Tensor:
        """The particles of this call: every stored state (exact mode) or a fresh uniform subset of ``max_reference``.

        :return: (M, D) tensor on the buffer's device
        """
        n_states = self.n_states()
        if n_states == 0:
            raise RuntimeError("the buffer holds no states yet: collect transitions before computing the k-NN reward")
        flat = self.buffer.next_observations[: self.buffer.size()].reshape(n_states, -1)
        if self.max_reference is not None and n_states > self.max_reference:
            # numpy draws distinct indices in O(size) when size << population (Floyd), else by a partial shuffle.
            flat = flat[self.rng.choice(n_states, size=self.max_reference, replace=False, shuffle=False)]
        self.last_reference_size = flat.shape[0]
        return th.as_tensor(flat, device=self.buffer.device)

    def distances(self, next_observations: th.Tensor) -> th.Tensor:
        """Raw k-NN distances of a batch of states to the buffer's states (no normalisation, no log).

        :param next_observations: (N, obs_dim)
        :return: (N,) float32
        """
        reference = self.reference_states()
        self.distance_evaluations += next_observations.shape[0] * reference.shape[0]
        return knn_distances(next_observations, reference, self.k, self.chunk_size)

    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        reward = self.distances(next_observations)
        if self.normalize:
            self.stats.update(reward.detach().cpu().numpy().astype(np.float64))
            reward = reward / max(float(np.sqrt(self.stats.var)), 1e-8)
        if self.log_distance:
            reward = th.log(self.log_offset + reward)
        return reward[:, None]


def entropy_kwargs(config: Any) -> dict[str, Any]:
    """The :class:`KNNStateEntropyReward` arguments of a run's ``explorer`` config section.

    :param config: the run's configuration
    """
    explorer = config.explorer
    return dict(k=explorer.k, log_distance=explorer.log_distance, max_reference=explorer.max_reference)


def explorer_of_config(env: GymEnv, config: Any, seed: int) -> tuple[OffPolicyAlgorithm, RelabelingReplayBuffer]:
    """A run's explorer and its buffer (to be shared by the whole run), from its config's ``explorer`` section.

    :param env: the run's training env
    :param config: the run's configuration
    :param seed: the run seed
    """
    explorer = config.explorer
    return make_explorer(
        env, buffer_size=config.buffer_size, seed=seed, entropy_kwargs=entropy_kwargs(config),
        batch_size=explorer.batch_size, learning_rate=explorer.learning_rate, learning_starts=explorer.learning_starts,
        policy_kwargs=dict(net_arch=explorer.net_arch),
        # Pre-training always relabels its k-NN reward; ``population.relabel`` applies to the MORL stage only.
        replay_buffer_kwargs=dict(relabel=True, scalarization=config.population.scalarization),
        device=config.device, verbose=0,
    )  # fmt: skip


def make_explorer(
    env: GymEnv | str,
    buffer_size: int = 1_000_000,
    seed: int | None = None,
    entropy_kwargs: dict[str, Any] | None = None,
    policy: str = "MlpPolicy",
    **sac_kwargs: Any,
) -> tuple[OffPolicyAlgorithm, RelabelingReplayBuffer]:
    """The pre-training explorer: an SB3 ``SAC`` whose relabelling buffer rewards it with the k-NN state entropy.

    The buffer is a :class:`~sb3_lemur.buffers.RelabelingReplayBuffer` with weight ``[1.0]``; the
    :class:`KNNStateEntropyReward` over that same buffer is attached after SAC creates it, so the intrinsic reward is
    computed at sample time through the relabelling path every learner uses. The buffer stores the native vector
    rewards from ``info["vector_reward"]`` as always; after pre-training it is handed to the population and the first
    queries, which attach their own reward function (``set_reward_function``) and weights.

    :param env: an env built by :func:`sb3_lemur.env_util.make_vec_env` (or any env reporting
        ``info["vector_reward"]``), or an MO env id, which is built that way with one env and ``seed``
    :param buffer_size: buffer capacity (it is later shared, so size it for the whole run)
    :param seed: seed of SAC (env, torch, numpy) and of the k-NN subset generator
    :param entropy_kwargs: arguments of :class:`KNNStateEntropyReward` (``k``, ``normalize``, ``log_distance``,
        ``max_reference``, ...)
    :param policy: SAC policy
    :param sac_kwargs: further ``SAC`` arguments; ``batch_size`` defaults to 128 and ``learning_rate`` to 3e-4 (the
        paper's explorer); ``replay_buffer_kwargs`` may add buffer options other than the reward and the weight
    :return: the explorer and its buffer
    """
    if "replay_buffer_class" in sac_kwargs:
        raise ValueError("make_explorer builds its own RelabelingReplayBuffer: drop replay_buffer_class")
    buffer_kwargs = dict(sac_kwargs.pop("replay_buffer_kwargs", None) or {})
    for key in ("reward_function", "weight"):
        if key in buffer_kwargs:
            raise ValueError(f"make_explorer sets the buffer's {key} itself: drop it from replay_buffer_kwargs")
    if isinstance(env, str):
        env = make_vec_env(env, n_envs=1, seed=seed)
    sac_kwargs.setdefault("batch_size", EXPLORER_BATCH_SIZE)
    sac_kwargs.setdefault("learning_rate", EXPLORER_LEARNING_RATE)
    # SB3's SAC for Box actions, SACDiscrete for Discrete ones (MO-LunarLander).
    explorer = make_member(
        env,
        policy,
        buffer_size=buffer_size,
        replay_buffer_class=RelabelingReplayBuffer,
        replay_buffer_kwargs=dict(buffer_kwargs, weight=[1.0]),
        seed=seed,
        **sac_kwargs,
    )
    buffer = explorer.replay_buffer
    assert isinstance(buffer, RelabelingReplayBuffer)
    buffer.set_reward_function(KNNStateEntropyReward(buffer, seed=seed, **(entropy_kwargs or {})))
    return explorer, buffer


def pretrain(
    explorer: OffPolicyAlgorithm, total_timesteps: int, callback: MaybeCallback = None, progress_bar: bool = False
) -> RelabelingReplayBuffer:
    """Run the explorer for ``total_timesteps`` more env steps (calls accumulate) and return its filled buffer.

    :param explorer: from :func:`make_explorer`
    :param total_timesteps: env steps to add
    :param callback: SB3 callback(s)
    :param progress_bar: show SB3's progress bar
    :return: the explorer's buffer, ready to be shared with the population
    """
    buffer = explorer.replay_buffer
    if not isinstance(buffer, RelabelingReplayBuffer) or not isinstance(buffer.reward_function, KNNStateEntropyReward):
        raise ValueError(
            "the explorer's buffer has no k-NN state-entropy reward (build it with make_explorer; after "
            "load_replay_buffer, call buffer.set_reward_function(KNNStateEntropyReward(buffer)))"
        )
    explorer.learn(
        total_timesteps, callback=callback, progress_bar=progress_bar, reset_num_timesteps=False, tb_log_name="explorer"
    )
    return buffer

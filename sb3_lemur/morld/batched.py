"""BatchedMORLDPopulation: MORL/D whose members all act at once, one env each, and learn in one fused update."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.morld.population import MORLDPopulation
from sb3_lemur.morld.stacked import CONTINUOUS_ONLY_MESSAGE, StackedBatch, StackedSAC
from sb3_lemur.preferences.segments import chronological_positions
from sb3_lemur.reward_models.base import TransitionReward
from sb3_lemur.scalarization import scalarize

ENGINES = ("sequential", "batched")
# How the batched engine runs its warm-up's solo turns (``warmup_turns``).
WARMUP_ENGINES = ("batched", "sequential")
# Member options (make_member / SAC keyword arguments) whose effect the fused update reproduces.
BATCHED_MEMBER_OPTIONS = {
    "learning_rate", "critic_learning_rate", "batch_size", "gamma", "tau", "learning_starts", "train_freq",
    "gradient_steps", "target_entropy_scale", "target_entropy_convention", "target_entropy", "ent_coef", "policy_kwargs",
    "device", "seed", "verbose",
    "buffer_size", "policy", "replay_buffer_class", "replay_buffer_kwargs", "stats_window_size", "tensorboard_log",
    # MemberSAC's options: the learning rate and the init are fused; the delayed actor and the vector critic only at
    # their defaults (UNFUSED_AT_DEFAULT).
    "ent_coef_learning_rate", "network_init", "actor_update_freq", "vector_critic",
}  # fmt: skip
UNFUSED_AT_DEFAULT = {"actor_update_freq": 1, "vector_critic": False}


def check_batched_engine(action_space: spaces.Space, member_kwargs: dict[str, Any]) -> None:
    """Stop a batched run before any work if its members cannot be batched: one line naming the key.

    :param action_space: the env's action space
    :param member_kwargs: the keyword arguments every member gets (``make_member``'s)
    :raises ValueError: for Discrete actions or a member option the fused update does not reproduce
    """
    if not isinstance(action_space, spaces.Box):
        raise ValueError(CONTINUOUS_ONLY_MESSAGE.format(space=action_space))
    for key, value in member_kwargs.items():
        if key not in BATCHED_MEMBER_OPTIONS or UNFUSED_AT_DEFAULT.get(key, value) != value:
            raise ValueError(
                f"member.{key} is not supported by population.engine: batched (use population.engine: sequential)"
            )
    train_freq = member_kwargs.get("train_freq", 1)
    if not isinstance(train_freq, int) and not (isinstance(train_freq, tuple | list) and str(train_freq[1]) == "step"):
        raise ValueError(f"member.train_freq {train_freq!r}: population.engine: batched counts it in steps (an int)")


def regroup_columns(storage: RelabelingReplayBuffer, n_columns: int) -> RelabelingReplayBuffer:
    """The same transitions spread over ``n_columns`` env columns (one per member's env), total capacity kept.

    Each new column holds one contiguous stretch of the old chronological order, so episode ids keep growing along
    every column and a segment is still one stretch of one episode. The oldest ``size mod n_columns`` transitions are
    dropped. Every array laid out ``(buffer_size, n_envs, ...)`` is regrouped, whatever its name.

    :param storage: a buffer (typically the pre-training explorer's, one column)
    :param n_columns: the new number of columns
    :return: a new buffer object sharing the reward function and settings, not the arrays
    """
    old_size, old_columns = storage.buffer_size, storage.n_envs
    capacity = max((old_size * old_columns) // n_columns, 1)
    positions = chronological_positions(storage)
    n_total = len(positions) * old_columns
    length = min(n_total // n_columns, capacity)
    drop = n_total - length * n_columns
    regrouped = object.__new__(type(storage))
    regrouped.__dict__.update(storage.__dict__)
    for name, array in vars(storage).items():
        if not isinstance(array, np.ndarray) or array.shape[:2] != (old_size, old_columns):
            continue
        # Chronological, column after column: (old_columns * n_stored, ...).
        sequence = array[positions].swapaxes(0, 1).reshape((n_total,) + array.shape[2:])
        sequence = sequence[drop:].reshape((n_columns, length) + array.shape[2:]).swapaxes(0, 1)
        new = np.zeros((capacity, n_columns) + array.shape[2:], dtype=array.dtype)
        if name == "cache_versions":
            new.fill(-1)
        new[:length] = sequence
        setattr(regrouped, name, new)
    regrouped.buffer_size = capacity
    regrouped.n_envs = n_columns
    regrouped.full = length == capacity
    regrouped.pos = 0 if regrouped.full else length
    regrouped.start_new_episodes()  # every column starts an episode of its own
    return regrouped


def regroup_columns_in_place(storage: RelabelingReplayBuffer, n_columns: int) -> None:
    """:func:`regroup_columns` into ``storage`` itself, so every holder of the object (the run, the population) sees
    the new layout. Views made before (:meth:`~sb3_lemur.buffers.RelabelingReplayBuffer.view`) record the old column
    count: make new ones.

    :param storage: the buffer
    :param n_columns: the new number of columns
    """
    storage.__dict__.update(regroup_columns(storage, n_columns).__dict__)


def sample_members(
    storage: RelabelingReplayBuffer,
    weights: np.ndarray,
    batch_size: int,
    shared: bool = False,
    device: th.device | str | None = None,
) -> StackedBatch:
    """Minibatches of N members from one storage, relabelled once and scalarised with each member's weight.

    Per member (``shared=False``) the indices are drawn exactly as N calls of ``sample()`` would draw them (SB3's
    global numpy generator, member after member), then gathered and relabelled in one go.

    :param storage: the shared buffer
    :param weights: (N, m) member weights
    :param batch_size: B
    :param shared: one index set for all members (their rewards still differ)
    :param device: where the members learn (default: the buffer's device)
    """
    n = len(weights)
    upper = storage.buffer_size if storage.full else storage.pos
    draws = 1 if shared else n
    rows = np.empty((draws, batch_size), dtype=np.int64)
    cols = np.empty((draws, batch_size), dtype=np.int64)
    for i in range(draws):
        rows[i] = np.random.randint(0, upper, size=batch_size)  # noqa: NPY002  (as SB3's sample())
        cols[i] = np.random.randint(0, high=storage.n_envs, size=(batch_size,))  # noqa: NPY002
    flat_rows, flat_cols = rows.reshape(-1), cols.reshape(-1)
    reward_function: TransitionReward | None = storage.reward_function
    weight_tensor = th.as_tensor(weights, dtype=th.float32, device=storage.device)
    if reward_function is not None and reward_function.depends_on_weight and storage.relabel:
        vectors = [storage.vector_rewards(rows[i % draws], cols[i % draws], weights[i]) for i in range(n)]
        vector = th.stack(vectors)
    else:
        vector = storage.vector_rewards(flat_rows, flat_cols).reshape(draws, batch_size, -1).expand(n, -1, -1)
    if storage.scalarization == "ws":
        rewards = (vector * weight_tensor[:, None, :]).sum(dim=-1)
    else:
        rewards = th.stack([scalarize(vector[i], weight_tensor[i], storage.scalarization) for i in range(n)])
    # The buffer's own gather (timeouts removed from the dones), reshaped to one minibatch per draw.
    observations, actions, next_observations, dones = storage.transitions_at(flat_rows, flat_cols)
    device = storage.device if device is None else device

    def stacked(tensor: th.Tensor) -> th.Tensor:
        return tensor.reshape(draws, batch_size, -1).to(device, th.float32)  # float, as preprocess_obs

    return StackedBatch(
        observations=stacked(observations),
        actions=stacked(actions),
        next_observations=stacked(next_observations),
        rewards=rewards.to(device, th.float32),
        dones=dones.reshape(draws, batch_size).to(device, th.float32),
    )


class BatchedMORLDPopulation(MORLDPopulation):
    """MORL/D with ``population.engine: batched``: every member acts in its own env and all learn in one fused update.

    Everything but the training part of a turn is :class:`MORLDPopulation`'s (evaluation, archive, transfer, PSA,
    logging, save / load). In a turn of ``steps`` env steps (over all members), each of ``ceil(steps / N)`` iterations
    steps env i with member i's stochastic action (all actors in one forward pass), adds the N transitions to the one
    shared relabelling buffer (column i = member i's env), and then, every ``train_freq`` iterations, makes
    ``gradient_steps`` fused updates of all members (:class:`StackedSAC`), each on its own minibatch scalarised with its
    own weight. So each member takes one gradient step per own env step, as one SB3 SAC does, and the population as
    many as the sequential engine (which adds only ``update_passes`` for the waiting members; that option does not
    apply here). The stacked state is pulled from the members at the start of a turn and pushed back at its end, so
    the members remain ordinary SB3 ``SAC`` objects for ``predict``, evaluation, transfer, the archive and zips.

    With ``warmup_turns`` > 0 the first turns are solo turns, as the sequential engine's: one member collects and takes
    one gradient step per env step (SB3's own ``train``), the others ``update_passes`` after it, and then evaluation,
    transfer and PSA as after any turn. ``warmup_turns = pop_size`` is MORL/D's first iteration, whose weight transfer
    hands each trained actor on to its untrained neighbours; all members act at once after it. ``warmup_engine``
    says how a solo turn collects: ``"batched"``, the turn's member acts in all N envs (``steps / N`` each, carrying
    on the episodes the previous member left there); ``"sequential"``, the sequential engine's own turn (one env,
    ``solo_env``, reset for each member; the storage in one column), so with the same seed the warm-up is the
    sequential engine's step for step. The storage is then regrouped into N columns, in place, at the first turn in
    which all members act.

    :param env: a VecEnv with one env per member (``num_envs == pop_size``)
    :param reward_function: as :class:`MORLDPopulation`
    :param eval_env: as :class:`MORLDPopulation`
    :param storage: a buffer to share; regrouped into ``pop_size`` columns if it has another number
    :param shared_minibatch: one index set for all members per gradient step instead of one each
    :param warmup_turns: solo turns before all members act at once
    :param warmup_engine: ``"batched"`` or ``"sequential"``: how the solo turns collect (above)
    :param solo_env: the one-env VecEnv of the sequential warm-up (the run's env; needed for ``"sequential"``)
    :param kwargs: the other :class:`MORLDPopulation` arguments
    """

    def __init__(
        self,
        env: VecEnv,
        reward_function: TransitionReward,
        eval_env: Any,
        storage: RelabelingReplayBuffer | None = None,
        shared_minibatch: bool = False,
        warmup_turns: int = 0,
        warmup_engine: str = "batched",
        solo_env: VecEnv | None = None,
        **kwargs: Any,
    ):
        if warmup_turns < 0:
            raise ValueError(f"warmup_turns must be >= 0, got {warmup_turns}")
        if warmup_engine not in WARMUP_ENGINES:
            raise ValueError(f"warmup_engine {warmup_engine!r} is unknown: use 'batched' or 'sequential'")
        sequential_warmup = warmup_engine == "sequential" and warmup_turns > 0
        if sequential_warmup and (solo_env is None or solo_env.num_envs != 1):
            raise ValueError("warmup_engine: sequential needs solo_env, a VecEnv with one env (the sequential engine's)")
        pop_size = int(kwargs.get("pop_size", 6))
        if not isinstance(env.action_space, spaces.Box):
            raise ValueError(CONTINUOUS_ONLY_MESSAGE.format(space=env.action_space))
        if env.num_envs != pop_size:
            raise ValueError(
                f"population.engine: batched needs one env per member: got {env.num_envs} envs for pop_size {pop_size}"
            )
        if not kwargs.get("shared_buffer", True):
            raise ValueError("population.shared_buffer: false needs population.engine: sequential")
        check_batched_engine(env.action_space, kwargs.get("member_kwargs") or {})
        if storage is not None and storage.n_envs != pop_size and not sequential_warmup:
            storage = regroup_columns(storage, pop_size)
        # A sequential warm-up makes the members on the one env, as the sequential engine does (SB3 seeds it).
        member_env = solo_env if sequential_warmup and solo_env is not None else env
        super().__init__(member_env, reward_function, eval_env, storage=storage, **kwargs)
        self.shared_minibatch = shared_minibatch
        self.warmup_turns = warmup_turns
        self.warmup_engine = warmup_engine
        self.batched_env = env
        self.stacked = StackedSAC(self.members)
        self._last_obs: np.ndarray | None = None
        self._iterations = 0

    def _collect_and_train(self, index: int, steps: int, callback: BaseCallback | None) -> int:
        """All members collect ``ceil(steps / N)`` env steps each and learn in fused updates.

        :param index: the turn's member (used by a solo turn only)
        :param steps: env steps over all members
        :param callback: SB3 callback, called once per iteration (N env steps); its model is member 0
        :return: env steps collected
        """
        if self._is_solo_turn(index):
            if self.warmup_engine == "sequential":
                return super()._collect_and_train(index, steps, callback)
            return self._solo_turn(index, steps, callback)
        self._enter_fused_phase()
        n, storage = self.pop_size, self.storage
        first = self.members[0]
        train_freq = first.train_freq.frequency
        gradient_steps = first.gradient_steps if first.gradient_steps >= 0 else train_freq
        batch_size = first.batch_size
        self.stacked.members = self.members  # load_members may have replaced them
        self.stacked.pull()
        self._begin_turn(first, callback)
        iterations = math.ceil(steps / n)
        updates = done_iterations = 0
        stopped = False
        while done_iterations < iterations and not stopped:
            done_iterations += 1
            if storage.size() * storage.n_envs < self.learning_starts:
                buffer_actions = self._random_actions(self.members)
            else:
                buffer_actions = self.stacked.act(self._last_obs)  # type: ignore[arg-type]  # reset before the first step: not None
            self._step(buffer_actions)
            for member in self.members:
                member.num_timesteps += 1
            self._iterations += 1
            if callback is not None:
                callback.update_locals(locals())
                if not callback.on_step():
                    stopped = True
            ready = storage.size() * storage.n_envs > self.learning_starts  # as SB3: after learning_starts transitions
            if ready and self._iterations % train_freq == 0:
                for _ in range(gradient_steps):
                    batch = sample_members(storage, self.weights, batch_size, self.shared_minibatch, self.stacked.device)
                    self.stacked.train_step(batch)
                    updates += 1
        self.stacked.push()
        for member in self.members:
            member._n_updates += updates
        if callback is not None:
            callback.on_training_end()
        return done_iterations * n

    def _is_solo_turn(self, index: int) -> bool:
        """Whether member ``index``'s turn in the current iteration is one of the first ``warmup_turns``."""
        return self.iteration * self.pop_size + index < self.warmup_turns

    def _enter_fused_phase(self) -> None:
        """After a sequential warm-up: the storage regrouped into one column per member (each member gets a new view)
        and the N envs in place of the one (reset at the next turn). Does nothing once done."""
        if self.storage.n_envs != self.pop_size:
            regroup_columns_in_place(self.storage, self.pop_size)
            for index, member in enumerate(self.members):
                member.replay_buffer = self.storage.view(self.weights[index])
        if self.env is not self.batched_env:
            self.env = self.batched_env
            for member in self.members:
                # What SB3's set_env does, whose check refuses another number of envs (the spaces are the same).
                member.env, member.n_envs, member._last_obs = self.batched_env, self.batched_env.num_envs, None
            self._last_obs = None

    def load_members(self, directory: Any) -> None:
        """:meth:`MORLDPopulation.load_members`, then the fused phase's storage and envs if the warm-up is over.

        :param directory: the folder
        """
        super().load_members(directory)
        if not self._is_solo_turn(self.current_member):
            self._enter_fused_phase()

    def _begin_turn(self, model: Any, callback: BaseCallback | None) -> None:
        """Start the turn's callback on ``model`` and reset the envs before the first turn.

        :param model: the SB3 algorithm the callback sees
        :param callback: SB3 callback or None
        """
        if callback is not None:
            callback.init_callback(model)
            callback.on_training_start(locals(), globals())
        if self._last_obs is None:
            self._last_obs = self.env.reset()  # type: ignore[assignment]  # a VecEnv observation array
            self.storage.start_new_episodes()

    def _random_actions(self, models: list[Any]) -> np.ndarray:
        """One uniformly random action per env, drawn from each env's model's action space (its own generator), squashed
        to [-1, 1] as SB3 stores actions.

        :param models: the model acting in each env
        """
        low, high = self.env.action_space.low, self.env.action_space.high  # type: ignore[attr-defined]  # a Box (check_batched_engine)
        return np.stack([2.0 * (m.action_space.sample() - low) / (high - low) - 1.0 for m in models])

    def _step(self, buffer_actions: np.ndarray) -> None:
        """Step every env with its row of ``buffer_actions`` (in [-1, 1]) and store the N transitions.

        :param buffer_actions: (N, action_dim) squashed actions, as SB3 stores them
        """
        env = self.env
        low, high = env.action_space.low, env.action_space.high  # type: ignore[attr-defined]  # a Box (check_batched_engine)
        new_obs, rewards, dones, infos = env.step(low + 0.5 * (buffer_actions + 1.0) * (high - low))
        next_obs = np.array(new_obs, copy=True)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                next_obs[i] = infos[i]["terminal_observation"]
        self.storage.add(self._last_obs, next_obs, buffer_actions, rewards, dones, infos)  # type: ignore[arg-type]  # reset before the first step: not None
        self._last_obs = new_obs  # type: ignore[assignment]  # a VecEnv observation array

    def _solo_turn(self, index: int, steps: int, callback: BaseCallback | None) -> int:
        """Member ``index`` alone acts in all N envs for ``ceil(steps / N)`` iterations and learns with SB3's ``train``
        (``gradient_steps`` per ``train_freq`` of its env steps, as in a sequential turn); then every other member takes
        ``update_passes`` gradient steps.

        :param index: the turn's member
        :param steps: env steps (over all N envs)
        :param callback: SB3 callback, called once per iteration; its model is the turn's member
        :return: env steps collected
        """
        n, storage = self.pop_size, self.storage
        member = self.members[index]
        train_freq = member.train_freq.frequency
        gradient_steps = member.gradient_steps if member.gradient_steps >= 0 else train_freq
        self._begin_turn(member, callback)
        iterations = math.ceil(steps / n)
        done_iterations = owed = 0
        stopped = False
        while done_iterations < iterations and not stopped:
            done_iterations += 1
            if storage.size() * storage.n_envs < self.learning_starts:
                buffer_actions = self._random_actions([member] * n)
            else:
                with th.no_grad():
                    observations = member.policy.obs_to_tensor(self._last_obs)[0]
                    buffer_actions = member.actor(observations, deterministic=False).cpu().numpy()
            self._step(buffer_actions)
            member.num_timesteps += n
            if callback is not None:
                callback.update_locals(locals())
                if not callback.on_step():
                    stopped = True
            if storage.size() * storage.n_envs > self.learning_starts:
                owed += n
                if owed >= train_freq:
                    member.train(gradient_steps=gradient_steps * (owed // train_freq), batch_size=member.batch_size)
                    owed %= train_freq
        if callback is not None:
            callback.on_training_end()
        if done_iterations == iterations:  # a stopped turn is finished by the next call, then the others update
            self._update_waiting_members(index)
        return done_iterations * n

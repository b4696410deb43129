"""SACDiscrete (discrete SAC as an SB3 algorithm), make_member's choice of class, and full learner-state transfer."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.monitor import Monitor

from sb3_lemur.buffers import RelabelingReplayBuffer
from sb3_lemur.morld.members import (
    SAC_FOR_DISCRETE_MESSAGE,
    check_sac_action_space,
    learner_state,
    load_learner_state,
    make_member,
)
from sb3_lemur.morld.sac_discrete import DiscreteSACPolicy, SACDiscrete
from sb3_lemur.reward_models.base import TransitionReward

pytestmark = pytest.mark.usefixtures("one_torch_thread")

RIGHT_ACTION = 1  # what TakeAction(1) rewards; neither the env's scalar reward nor its native vector does


class PickActionEnv(gym.Env):
    """Ten-step episodes of random 2-dim observations; three actions; native vector reward ``[a == 0, a == 2]``.

    The scalar reward (what SB3 sees) is ``a == 0`` and the native vector sits in ``info["vector_reward"]``, as
    MO-Gymnasium's ``LinearReward`` does. With ``continuous=True`` the action is a 1-dim Box instead.
    """

    def __init__(self, continuous: bool = False, horizon: int = 10):
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32) if continuous else spaces.Discrete(3)
        self.reward_space = spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
        self.horizon = horizon
        self._t = 0

    def _obs(self) -> np.ndarray:
        return self.np_random.uniform(-1.0, 1.0, size=2).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        self._t += 1
        a = int(np.round(np.asarray(action).reshape(-1)[0]))
        vector = np.array([a == 0, a == 2], dtype=np.float32)
        return self._obs(), float(vector[0]), False, self._t >= self.horizon, {"vector_reward": vector}


class TakeAction(TransitionReward):
    """m = 1: reward 1 for the given discrete action, 0 otherwise (actions arrive as floats of shape (1,))."""

    def __init__(self, action: int):
        super().__init__()
        self.action = action

    @property
    def reward_dim(self) -> int:
        return 1

    def __call__(self, observations, actions, next_observations, native_rewards=None, member_weights=None):
        assert native_rewards is None
        return (actions[:, :1].round() == self.action).float()


class KeyRecorder(KVWriter):
    """A logger output that remembers every key it was asked to write."""

    def __init__(self) -> None:
        self.keys: set[str] = set()

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        self.keys.update(key_values)


def tiny_discrete(env: gym.Env | None = None, **kwargs: Any) -> SACDiscrete:
    defaults: dict[str, Any] = dict(
        learning_starts=50,
        batch_size=32,
        buffer_size=2000,
        gamma=0.5,
        learning_rate=3e-3,
        policy_kwargs=dict(net_arch=[16, 16]),
        seed=0,
        device="cpu",
    )
    defaults.update(kwargs)
    return SACDiscrete("MlpPolicy", env if env is not None else PickActionEnv(), **defaults)


def probe_observations(n: int = 64) -> np.ndarray:
    return np.random.default_rng(123).uniform(-1.0, 1.0, size=(n, 2)).astype(np.float32)


# ---------------------------------------------------------------------------------------------------- learning
def test_learns_cartpole_well_above_random():
    """Random play scores about 22 on CartPole-v1; 4000 steps of SACDiscrete reach well over 100."""
    model = SACDiscrete(
        "MlpPolicy",
        gym.make("CartPole-v1"),
        learning_starts=300,
        batch_size=64,
        buffer_size=10_000,
        train_freq=2,
        learning_rate=3e-3,
        tau=0.02,
        target_entropy_scale=0.3,
        policy_kwargs=dict(net_arch=[32, 32]),
        seed=0,
        device="cpu",
    )
    model.learn(4000)
    mean_return, _ = evaluate_policy(model, Monitor(gym.make("CartPole-v1")), n_eval_episodes=5, deterministic=True)
    assert mean_return > 100


def test_learns_the_relabelled_reward_through_the_relabelling_buffer():
    """The buffer's reward (action 1) is learned, not the env's scalar (action 0) nor the native vector (0 or 2)."""
    model = tiny_discrete(
        replay_buffer_class=RelabelingReplayBuffer,
        replay_buffer_kwargs=dict(reward_function=TakeAction(RIGHT_ACTION), weight=[1.0]),
    )
    assert isinstance(model.replay_buffer, RelabelingReplayBuffer)
    model.learn(600)
    samples = model.replay_buffer.sample(16)
    assert samples.actions.shape == (16, 1)
    assert th.equal(samples.rewards, (samples.actions.round() == RIGHT_ACTION).float())
    greedy, _ = model.predict(probe_observations(), deterministic=True)
    assert greedy.shape == (64,)
    assert np.all(greedy == RIGHT_ACTION)
    with th.no_grad():
        for q_values in model.critic(th.as_tensor(probe_observations())):
            assert th.all(q_values.argmax(dim=1) == RIGHT_ACTION)


def test_learn_continues_in_chunks_with_learning_starts_counted_once():
    model = tiny_discrete()
    model.learn(100)
    updates = model._n_updates
    model.learn(100, reset_num_timesteps=False)
    assert model.num_timesteps == 200
    assert model._n_updates - updates == 100


def test_predict_samples_unless_deterministic():
    model = tiny_discrete()
    obs = np.zeros((200, 2), dtype=np.float32)
    greedy, _ = model.predict(obs, deterministic=True)
    sampled, _ = model.predict(obs, deterministic=False)
    assert len(set(greedy.tolist())) == 1
    assert len(set(sampled.tolist())) > 1
    single, _ = model.predict(obs[0])
    assert single.shape == () and 0 <= int(single) < 3


def test_target_entropy_and_ent_coef_settings():
    assert tiny_discrete().target_entropy == pytest.approx(0.98 * np.log(3))
    assert tiny_discrete(target_entropy_scale=0.3).target_entropy == pytest.approx(0.3 * np.log(3))
    assert tiny_discrete(target_entropy=0.5).target_entropy == 0.5
    assert th.exp(tiny_discrete(ent_coef="auto_0.1").log_ent_coef).item() == pytest.approx(0.1)
    fixed = tiny_discrete(ent_coef=0.05)
    assert fixed.log_ent_coef is None and fixed.ent_coef_optimizer is None
    assert fixed.ent_coef_tensor.item() == pytest.approx(0.05)
    with pytest.raises(ValueError, match="target_entropy_scale"):
        tiny_discrete(target_entropy_scale=1.5)
    for malformed in ("automatic", "auto_0", "auto_x", "high"):
        with pytest.raises(ValueError, match="ent_coef"):
            tiny_discrete(ent_coef=malformed)


def test_net_arch_and_twin_critics_shape():
    model = tiny_discrete(policy_kwargs=dict(net_arch=dict(pi=[8], qf=[12, 12])))
    assert isinstance(model.policy, DiscreteSACPolicy)
    obs = th.zeros(5, 2)
    assert model.actor.action_logits(obs).shape == (5, 3)
    q_values = model.critic(obs)
    assert len(q_values) == 2 and all(q.shape == (5, 3) for q in q_values)
    assert [m.out_features for m in model.critic.qf0 if isinstance(m, th.nn.Linear)] == [12, 12, 3]
    assert [m.out_features for m in model.actor.logits_net if isinstance(m, th.nn.Linear)] == [8, 3]


def test_logs_the_same_training_keys_as_sac():
    model = tiny_discrete(learning_starts=20)
    recorder = KeyRecorder()
    model.set_logger(Logger(folder=None, output_formats=[recorder]))
    model.learn(120, log_interval=1)
    assert {"train/actor_loss", "train/critic_loss", "train/ent_coef", "train/ent_coef_loss"} <= recorder.keys


def test_save_load_round_trip(tmp_path):
    model = tiny_discrete()
    model.learn(150)
    model.save(tmp_path / "member.zip")
    loaded = SACDiscrete.load(tmp_path / "member.zip", device="cpu")
    obs = probe_observations()
    assert np.array_equal(model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0])
    th.manual_seed(7)
    sampled = model.predict(obs)[0]
    th.manual_seed(7)
    assert np.array_equal(sampled, loaded.predict(obs)[0])
    assert_same_learner_state(learner_state(model), learner_state(loaded))
    assert loaded.target_entropy == model.target_entropy
    # The loaded model keeps training, with its own optimizer attached to its own temperature.
    loaded.set_env(PickActionEnv())
    loaded.learn(60, reset_num_timesteps=False)
    assert loaded.ent_coef_optimizer.param_groups[0]["params"][0] is loaded.log_ent_coef


def test_discrete_sac_refuses_a_box_action_space():
    with pytest.raises(AssertionError, match="Discrete"):
        tiny_discrete(PickActionEnv(continuous=True))


# ---------------------------------------------------------------------------------------------------- members
def test_make_member_picks_the_class_from_the_action_space():
    discrete = make_member(PickActionEnv(), learning_starts=10, device="cpu", seed=0)
    continuous = make_member(PickActionEnv(continuous=True), learning_starts=10, device="cpu", seed=0)
    assert type(discrete) is SACDiscrete
    assert type(continuous) is SAC
    assert continuous.target_entropy == -1.0  # SB3's "auto" kept


def test_make_member_target_entropy_scale_in_each_convention():
    discrete = make_member(PickActionEnv(), target_entropy_scale=0.3, device="cpu")
    assert discrete.target_entropy == pytest.approx(0.3 * np.log(3))
    # MORL-Generalization's MO-SAC (the paper's implementation): the scale is a discrete-action setting; a continuous
    # member keeps -action_dim whatever the scale. "scaled" is the other reading, -scale * action_dim.
    continuous = make_member(PickActionEnv(continuous=True), target_entropy_scale=0.3, device="cpu")
    assert continuous.target_entropy == pytest.approx(-1.0)
    scaled = make_member(
        PickActionEnv(continuous=True), target_entropy_scale=0.5, target_entropy_convention="scaled", device="cpu"
    )
    assert scaled.target_entropy == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="target_entropy_convention"):
        make_member(PickActionEnv(continuous=True), target_entropy_scale=0.5, target_entropy_convention="x", device="cpu")
    with pytest.raises(ValueError, match="not both"):
        make_member(PickActionEnv(), target_entropy_scale=0.3, target_entropy=0.2, device="cpu")


def test_sac_on_a_discrete_space_gets_a_one_line_error():
    env = gym.make("CartPole-v1")
    with pytest.raises(ValueError) as error:
        make_member(env, member_class=SAC, device="cpu")
    message = str(error.value)
    assert message == SAC_FOR_DISCRETE_MESSAGE.format(env="CartPole-v1", space="Discrete(2)")
    assert "\n" not in message and "use SACDiscrete" in message
    with pytest.raises(ValueError, match="use SACDiscrete"):
        check_sac_action_space(spaces.Discrete(4), allow_discrete=False)


@pytest.mark.parametrize(
    "space",
    [spaces.MultiDiscrete([2, 3]), spaces.MultiBinary(3), spaces.Box(-np.inf, np.inf, shape=(2,))],
    ids=["multidiscrete", "multibinary", "unbounded-box"],
)
def test_unsupported_action_spaces_are_refused(space):
    with pytest.raises(ValueError, match="action space"):
        check_sac_action_space(space)


def test_supported_action_spaces_pass_through():
    box = spaces.Box(-1.0, 1.0, shape=(2,))
    assert check_sac_action_space(box) is box
    assert check_sac_action_space(PickActionEnv()) == spaces.Discrete(3)


# ---------------------------------------------------------------------------------------------------- learner state
def assert_same_learner_state(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Recursively equal tensors, numbers and containers."""
    assert a.keys() == b.keys()
    for key in a:
        assert_equal_nested(a[key], b[key], key)


def assert_equal_nested(a: Any, b: Any, where: str) -> None:
    if isinstance(a, th.Tensor):
        assert isinstance(b, th.Tensor) and th.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            assert_equal_nested(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_equal_nested(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def all_tensors(state: Any) -> list[th.Tensor]:
    if isinstance(state, th.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for value in state.values() for t in all_tensors(value)]
    if isinstance(state, (list, tuple)):
        return [t for value in state for t in all_tensors(value)]
    return []


def member_pair(continuous: bool) -> tuple[Any, Any]:
    """Two members of one kind, trained apart (different seeds) so that every piece of state differs."""
    kwargs = dict(learning_starts=30, batch_size=16, buffer_size=500, policy_kwargs=dict(net_arch=[8]), device="cpu")
    source = make_member(PickActionEnv(continuous=continuous), seed=0, **kwargs)
    target = make_member(PickActionEnv(continuous=continuous), seed=1, **kwargs)
    source.learn(80)
    target.learn(60)
    return source, target


@pytest.mark.parametrize("continuous", [False, True], ids=["SACDiscrete", "SAC"])
def test_learner_state_copies_every_piece(continuous):
    source, target = member_pair(continuous)
    assert not th.equal(source.log_ent_coef, target.log_ent_coef)
    snapshot = learner_state(source)
    assert {"actor", "critic", "critic_target", "log_ent_coef", "actor.optimizer", "critic.optimizer"} <= snapshot.keys()
    assert snapshot["ent_coef_optimizer"]["state"], "the temperature's Adam moments are part of the state"
    load_learner_state(target, snapshot)
    assert_same_learner_state(learner_state(target), learner_state(source))
    # The optimizers still drive the target's own tensors, not the source's.
    assert target.ent_coef_optimizer.param_groups[0]["params"][0] is target.log_ent_coef
    assert all(p is q for p, q in zip(target.actor.optimizer.param_groups[0]["params"], target.actor.parameters()))
    source_ptrs = {t.data_ptr() for t in all_tensors(learner_state_live(source))}
    assert not source_ptrs & {t.data_ptr() for t in all_tensors(learner_state_live(target))}

    # Training the source afterwards leaves the target and the snapshot as they were.
    loaded = learner_state(target)
    frozen = learner_state(source)
    source.learn(40, reset_num_timesteps=False)
    assert_same_learner_state(learner_state(target), loaded)
    assert_same_learner_state(snapshot, frozen)
    assert not th.equal(source.log_ent_coef, target.log_ent_coef)


def learner_state_live(model: Any) -> dict[str, Any]:
    """The member's live tensors (no copies), to check that source and target share none."""
    optimizers = [model.actor.optimizer, model.critic.optimizer, model.ent_coef_optimizer]
    return {
        "networks": [getattr(model, name).state_dict() for name in ("actor", "critic", "critic_target")],
        "log_ent_coef": model.log_ent_coef,
        "optimizers": [optimizer.state for optimizer in optimizers],
    }


@pytest.mark.parametrize("continuous", [False, True], ids=["SACDiscrete", "SAC"])
def test_after_loading_the_target_trains_exactly_like_the_source(continuous):
    """Nothing that training reads is left behind: the same batches give the same updates on both members."""
    source, target = member_pair(continuous)
    load_learner_state(target, learner_state(source))
    target.replay_buffer = source.replay_buffer
    for model in (source, target):
        np.random.seed(3)
        th.manual_seed(3)
        model.train(gradient_steps=5, batch_size=16)
    assert_same_learner_state(learner_state(target), learner_state(source))


def test_loading_refuses_another_kind_or_temperature_mode():
    discrete = tiny_discrete()
    continuous = make_member(PickActionEnv(continuous=True), device="cpu")
    with pytest.raises(ValueError, match="Discrete"):
        load_learner_state(continuous, learner_state(discrete))
    with pytest.raises(ValueError, match="ent_coef"):
        load_learner_state(tiny_discrete(ent_coef=0.1), learner_state(discrete))


def test_a_fixed_temperature_is_copied_too():
    source, target = tiny_discrete(ent_coef=0.2), tiny_discrete(ent_coef=0.05, seed=1)
    load_learner_state(target, learner_state(source))
    assert target.ent_coef_tensor.item() == pytest.approx(0.2)
    assert target.ent_coef_optimizer is None
    assert_same_learner_state(learner_state(target), learner_state(source))

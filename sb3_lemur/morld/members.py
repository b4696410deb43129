"""Population members: the right SAC for an env's action space, and copies of a member's full learner state."""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.vec_env import VecEnv

from sb3_lemur.morld.member_sac import MEMBER_SAC_OPTIONS, MemberSAC, TwoRateSAC, uses_member_sac
from sb3_lemur.morld.sac_discrete import SACDiscrete

SAC_FOR_DISCRETE_MESSAGE = (
    "SAC needs a continuous (Box) action space; {env} has {space}: use SACDiscrete (make_member picks it)"
)
UNSUPPORTED_SPACE_MESSAGE = (
    "{env} has action space {space}: population members support Box (SAC) and Discrete (SACDiscrete) only; "
    "wrap the env to expose one of them"
)
UNBOUNDED_BOX_MESSAGE = (
    "{env} has action space {space} with infinite bounds: SAC squashes actions into [low, high], "
    "so give the Box finite bounds (e.g. gymnasium.wrappers.ClipAction over a bounded space)"
)

# Optimizers of a member, by attribute path; ent_coef_optimizer is None when the temperature is fixed.
_OPTIMIZERS = ("actor.optimizer", "critic.optimizer", "ent_coef_optimizer")
_NETWORKS = ("actor", "critic", "critic_target")


def _describe(env_or_space: Any) -> str:
    """A short name of an env for messages: its id where known."""
    if isinstance(env_or_space, spaces.Space):
        return "the env"
    if isinstance(env_or_space, VecEnv):
        try:
            spec = env_or_space.get_attr("spec", [0])[0]
        except (AttributeError, IndexError):
            spec = None
        return spec.id if spec is not None else type(env_or_space).__name__
    if isinstance(env_or_space, gym.Env):
        spec = env_or_space.spec
        return spec.id if spec is not None else type(env_or_space.unwrapped).__name__
    return type(env_or_space).__name__


def check_sac_action_space(
    env_or_space: gym.Env | VecEnv | spaces.Space, allow_discrete: bool = True
) -> spaces.Box | spaces.Discrete:
    """The action space of an env if a population member can act in it; a one-line ``ValueError`` otherwise.

    :param env_or_space: a Gymnasium env, an SB3 VecEnv, or an action space
    :param allow_discrete: False when the caller insists on SB3's ``SAC`` (Box only)
    :return: the action space (``Box`` with finite bounds, or ``Discrete``)
    :raises ValueError: for any other space, an unbounded Box, or a Discrete space when ``allow_discrete`` is False
    """
    space = env_or_space if isinstance(env_or_space, spaces.Space) else getattr(env_or_space, "action_space", None)
    name = _describe(env_or_space)
    if isinstance(space, spaces.Discrete):
        if not allow_discrete:
            raise ValueError(SAC_FOR_DISCRETE_MESSAGE.format(env=name, space=space))
        return space
    if isinstance(space, spaces.Box):
        if not np.all(np.isfinite(space.low)) or not np.all(np.isfinite(space.high)):
            raise ValueError(UNBOUNDED_BOX_MESSAGE.format(env=name, space=space))
        return space
    raise ValueError(UNSUPPORTED_SPACE_MESSAGE.format(env=name, space=space))


TARGET_ENTROPY_CONVENTIONS = ("morl_generalization", "scaled")


def make_member(
    env: gym.Env | VecEnv,
    policy: str = "MlpPolicy",
    member_class: type[OffPolicyAlgorithm] | None = None,
    target_entropy_scale: float | None = None,
    target_entropy_convention: str = "morl_generalization",
    **sac_kwargs: Any,
) -> OffPolicyAlgorithm:
    """A population member for ``env``: SB3's ``SAC`` for a Box action space, :class:`SACDiscrete` for a Discrete one.

    ``target_entropy_scale`` sets the entropy target, in the convention of the MORL-Generalization benchmark's MO-SAC
    (the implementation the paper runs, Appendix E) unless ``target_entropy_convention="scaled"``:

    - Discrete: ``target_entropy = scale * log(n_actions)``, a fraction of the maximum entropy (SACDiscrete's
      default is 0.98; LEMUR's hyperparameter table uses 0.3). Smaller asks for a more deterministic policy.
    - Box, ``"morl_generalization"`` (default): the benchmark's continuous MO-SAC has no scale; its target is
      ``-action_dim`` (SB3's ``"auto"``), so the scale is not used.
    - Box, ``"scaled"``: ``target_entropy = -scale * action_dim`` (a Gaussian's entropy has no maximum, so the scale
      multiplies SB3's heuristic; smaller asks for *more* entropy here).

    ``None`` keeps each class's own default (SB3's ``"auto"``; 0.98 for SACDiscrete).

    :param env: the env the member learns in (its action space picks the class)
    :param policy: the policy alias, as SB3 (``"MlpPolicy"``)
    :param member_class: force a class (e.g. ``SAC``); None picks by action space
    :param target_entropy_scale: see above; cannot be combined with an explicit ``target_entropy``
    :param target_entropy_convention: ``"morl_generalization"`` or ``"scaled"``, how a Box member reads the scale
    :param sac_kwargs: the remaining SAC constructor arguments (``learning_rate``, ``replay_buffer_class``, ...);
        ``critic_learning_rate`` picks :class:`TwoRateSAC` (a ``SAC`` subclass) for Box actions; any of
        ``ent_coef_learning_rate``, ``actor_update_freq``, ``vector_critic`` (with ``reward_dim``) picks
        :class:`~sb3_lemur.morld.member_sac.MemberSAC`
    :raises ValueError: for an action space no member supports, or ``SAC`` forced on a Discrete space
    """
    forced_sac = member_class is not None and issubclass(member_class, SAC)
    space = check_sac_action_space(env, allow_discrete=not forced_sac)
    critic_learning_rate = sac_kwargs.pop("critic_learning_rate", None)
    member_options = {key: sac_kwargs.pop(key) for key in MEMBER_SAC_OPTIONS if key in sac_kwargs}
    reward_dim = sac_kwargs.pop("reward_dim", None)
    if member_class is None:
        member_class = SACDiscrete if isinstance(space, spaces.Discrete) else SAC
    if critic_learning_rate is not None:
        if not issubclass(member_class, SAC):
            raise ValueError("critic_learning_rate is supported for continuous-action (SAC) members only")
        member_class = TwoRateSAC
        sac_kwargs["critic_learning_rate"] = critic_learning_rate
    if uses_member_sac(member_options):
        if not issubclass(member_class, SAC):
            names = ", ".join(k for k in member_options)
            raise ValueError(f"member.{names} are supported for continuous-action (SAC) members only: remove them")
        member_class = MemberSAC
        sac_kwargs.update(member_options, reward_dim=reward_dim)
    if target_entropy_scale is not None:
        if sac_kwargs.get("target_entropy", "auto") != "auto":
            raise ValueError("give either target_entropy or target_entropy_scale, not both")
        if target_entropy_convention not in TARGET_ENTROPY_CONVENTIONS:
            raise ValueError(
                f"target_entropy_convention {target_entropy_convention!r} is unknown: use one of {TARGET_ENTROPY_CONVENTIONS}"
            )
        if issubclass(member_class, SACDiscrete):
            sac_kwargs["target_entropy_scale"] = target_entropy_scale
        elif target_entropy_convention == "scaled":
            sac_kwargs["target_entropy"] = -float(target_entropy_scale) * float(get_action_dim(space))
        else:
            sac_kwargs["target_entropy"] = -float(get_action_dim(space))
    return member_class(policy, env, **sac_kwargs)


def _resolve(model: OffPolicyAlgorithm, path: str) -> Any:
    obj: Any = model
    for part in path.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


def learner_state(model: OffPolicyAlgorithm) -> dict[str, Any]:
    """A deep copy of a member's full learner state, for weight transfer between members of either kind.

    It holds what training changes and SB3's ``get_parameters()`` partly omits: actor, critic and target critic
    parameters (with batch-norm statistics), the entropy temperature ``log_ent_coef`` (or the fixed
    ``ent_coef_tensor``) and the state of every optimizer. Counters (``num_timesteps``, ``_n_updates``), the replay
    buffer and the hyperparameters stay with each member.

    :param model: an SB3 ``SAC`` or a :class:`SACDiscrete`
    :return: a dict that shares no tensor with ``model``
    """
    state: dict[str, Any] = {"kind": type(model.action_space).__name__}
    for name in _NETWORKS:
        state[name] = copy.deepcopy(getattr(model, name).state_dict())
    log_ent_coef = getattr(model, "log_ent_coef", None)
    state["log_ent_coef"] = None if log_ent_coef is None else log_ent_coef.detach().clone()
    ent_coef_tensor = getattr(model, "ent_coef_tensor", None) if log_ent_coef is None else None
    state["ent_coef_tensor"] = None if ent_coef_tensor is None else ent_coef_tensor.detach().clone()
    for path in _OPTIMIZERS:
        optimizer = _resolve(model, path)
        state[path] = None if optimizer is None else copy.deepcopy(optimizer.state_dict())
    return state


def load_learner_state(model: OffPolicyAlgorithm, state: dict[str, Any]) -> None:
    """Overwrite a member's full learner state with one taken by :func:`learner_state`.

    Tensors are copied in place (the optimizers keep pointing at the member's own parameters and ``log_ent_coef``),
    and the snapshot is copied again, so one snapshot can be loaded into several members that then train apart.

    :param model: the member to overwrite; same kind and network sizes as the source
    :param state: from :func:`learner_state`
    :raises ValueError: if the kinds or the entropy settings (learned vs fixed temperature) differ
    """
    kind = type(model.action_space).__name__
    if state["kind"] != kind:
        raise ValueError(f"cannot load the learner state of a {state['kind']} member into a {kind} member")
    log_ent_coef = getattr(model, "log_ent_coef", None)
    if (log_ent_coef is None) != (state["log_ent_coef"] is None):
        raise ValueError("source and target members differ in ent_coef: both must learn it ('auto') or both fix it")
    for name in _NETWORKS:
        getattr(model, name).load_state_dict(copy.deepcopy(state[name]))
    with th.no_grad():
        if log_ent_coef is not None:
            log_ent_coef.copy_(state["log_ent_coef"])
        elif state["ent_coef_tensor"] is not None:
            model.ent_coef_tensor = state["ent_coef_tensor"].clone().to(model.device)  # type: ignore[attr-defined]  # SAC creates ent_coef_tensor only for a fixed coefficient, as here
    for path in _OPTIMIZERS:
        optimizer = _resolve(model, path)
        if optimizer is not None and state[path] is not None:
            optimizer.load_state_dict(copy.deepcopy(state[path]))

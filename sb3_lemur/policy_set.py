"""The run's policy set: its Pareto archive as SB3 zips that plain Stable-Baselines3 loads, with their weights, steps,
learned and (with scripted teachers) true returns, in ``RUN_DIR/policy_set/``; and choosing one for a trade-off.

Each archived policy becomes a model of a plain library class: a continuous-action member (SB3 ``SAC`` or one of the
project's SAC subclasses) becomes a ``stable_baselines3.SAC`` (a vector critic is scalarised by the weight it was
trained with, which is exact: the scalarised value is linear in the critic's last layer); a PPO member stays a
``stable_baselines3.PPO``; a discrete-action member is the project's :class:`~sb3_lemur.morld.sac_discrete.SACDiscrete`
and an Envelope member the project's ``EnvelopeQ`` (load those with ``sb3_lemur`` installed). Nothing of the run's
buffer or reward goes into a zip.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import cloudpickle
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import TrainFreq

from sb3_lemur.atomic_io import write_atomically
from sb3_lemur.morld.archive import ArchiveEntry
from sb3_lemur.scalarization import check_weight

POLICY_SET_DIR = "policy_set"
INDEX_FILE = "policy_set.json"
FORMAT_VERSION = 1


@dataclass
class PolicyRecord:
    """One policy of a written set, as ``policy_set.json`` lists it.

    :param file: the zip's name inside the set's folder
    :param load_with: the class that loads it (``stable_baselines3.SAC``, ...)
    :param weight: (m,) the member's weight when it was archived
    :param member: the member it came from
    :param step: the population's env steps when it was archived
    :param learned_return: (m,) its discounted learned returns, as the archive holds them (what the choice scores)
    :param replayed_learned_return: (m,) undiscounted learned returns of the re-play at the end, or None
    :param true_return: (m,) undiscounted true teacher returns of the re-play (scripted teachers), or None
    """

    file: str
    load_with: str
    weight: list[float]
    member: int
    step: int
    learned_return: list[float]
    replayed_learned_return: list[float] | None = None
    true_return: list[float] | None = None


def _foreign_keys(model: BaseAlgorithm, keep: tuple[str, ...] = ("policy_class",)) -> list[str]:
    """The attributes SB3 would save that refer to this package (the run's buffer class, its reward): left out of an
    exported zip, so that loading it needs nothing but the classes named in ``keep``."""
    excluded = set(model._excluded_save_params())
    foreign = []
    for key, value in model.__dict__.items():
        if key in excluded or key in keep:
            continue
        try:
            payload = cloudpickle.dumps(value)
        except Exception:  # noqa: BLE001  (what cannot be pickled is not saved by SB3 either)
            foreign.append(key)
            continue
        if b"sb3_lemur" in payload or b"wrappers." in payload:
            foreign.append(key)
    return foreign


def _scalarised_critic(state: dict[str, th.Tensor], prefix: str) -> dict[str, th.Tensor]:
    """A vector critic's parameters as a scalar SB3 critic's: each Q-network's last layer ``W, b`` becomes
    ``w @ W, w @ b`` with ``w`` its ``scalarization_weight`` (the critic's output is ``(W h + b) . w``)."""
    weight_key = f"{prefix}scalarization_weight"
    if weight_key not in state:
        return {k: v for k, v in state.items() if k.startswith(prefix)}
    w = state[weight_key].float()
    out = {k: v for k, v in state.items() if k.startswith(prefix) and k != weight_key}
    networks = {k.split(".")[1] for k in out if k.startswith(f"{prefix}qf")}
    for network in networks:
        layers = [int(k.split(".")[2]) for k in out if k.startswith(f"{prefix}{network}.") and k.endswith(".weight")]
        last = f"{prefix}{network}.{max(layers)}"
        out[f"{last}.weight"] = (w @ out[f"{last}.weight"].float()).unsqueeze(0)
        out[f"{last}.bias"] = (w @ out[f"{last}.bias"].float()).reshape(1)
    return out


def plain_sac(member: SAC, policy_state: dict[str, th.Tensor]) -> SAC:
    """A ``stable_baselines3.SAC`` with an archived policy of a SAC-family member (its class's extras left out).

    :param member: the member (SB3 ``SAC`` or a subclass) whose hyperparameters and spaces the model takes
    :param policy_state: the archived ``policy.state_dict()``
    """
    policy_kwargs = {k: v for k, v in member.policy_kwargs.items() if k != "reward_dim"}
    log_ent_coef = getattr(member, "log_ent_coef", None)
    ent_coef: Any = member.ent_coef if log_ent_coef is None else f"auto_{float(th.exp(log_ent_coef.detach()).item())}"
    train_freq = cast(TrainFreq, member.train_freq)  # SB3 makes it a TrainFreq at setup
    no_env: Any = None  # the model is built without an env; its spaces are set below, as SAC.load does
    model = SAC(
        "MlpPolicy", no_env, learning_rate=member.learning_rate, buffer_size=1, learning_starts=member.learning_starts,
        batch_size=member.batch_size, tau=member.tau, gamma=member.gamma,
        train_freq=(train_freq.frequency, train_freq.unit.value), gradient_steps=member.gradient_steps,
        ent_coef=ent_coef, target_entropy=member.target_entropy, policy_kwargs=policy_kwargs, device="cpu",
        _init_setup_model=False,
    )  # fmt: skip
    model.observation_space, model.action_space, model.n_envs = member.observation_space, member.action_space, 1
    model._setup_model()
    state = {k: v for k, v in policy_state.items() if k.startswith("actor.")}
    state.update(_scalarised_critic(policy_state, "critic."))
    state.update(_scalarised_critic(policy_state, "critic_target."))
    model.policy.load_state_dict({k: v.to(th.float32) for k, v in state.items()})
    model.buffer_size = 1_000_000  # SB3's default, for training on: the set holds no buffer
    return model


def _load_class(model: BaseAlgorithm) -> str:
    """The import path of the class that loads ``model``'s zip (SB3's public names for SB3's classes)."""
    module = type(model).__module__
    root = "stable_baselines3" if module.startswith("stable_baselines3") else module
    return f"{root}.{type(model).__name__}"


def save_policy(member: Any, entry: ArchiveEntry, path: Path) -> str:
    """Write one archived policy as an SB3 zip that its library class loads; return that class's import path.

    :param member: a member of the population (its class, spaces and hyperparameters); left as it was
    :param entry: the archived policy
    :param path: the zip to write
    """
    if isinstance(member, SAC):
        plain_sac(member, entry.policy_state).save(path)
        return "stable_baselines3.SAC"
    # An SB3 algorithm of another class (PPO, SACDiscrete), or a member acting through a shared weight-conditioned
    # network (Envelope): the archived parameters go into it for the time of the save.
    model: BaseAlgorithm = member if isinstance(member, BaseAlgorithm) else member.model
    with _acting_with(member, entry.policy_state):
        model.save(path, exclude=_foreign_keys(model))
    return _load_class(model)


def policy_model(member: Any, entry: ArchiveEntry) -> Any:
    """An in-memory model that acts with an archived policy (``predict`` as SB3's), for :meth:`LEMUR.policy_for`.

    :param member: a member of the population
    :param entry: the archived policy
    """
    if isinstance(member, SAC):
        return plain_sac(member, entry.policy_state)
    if isinstance(member, BaseAlgorithm):
        return type(member).load(_saved_zip(member, entry), device="cpu")
    # A shared weight-conditioned network (Envelope): a copy of the member acting with the archived parameters.
    twin = copy.copy(member)
    twin.policy = copy.deepcopy(member.policy)
    twin.policy.load_state_dict(entry.policy_state)
    return twin


def _saved_zip(member: BaseAlgorithm, entry: ArchiveEntry) -> io.BytesIO:
    buffer = io.BytesIO()
    with _acting_with(member, entry.policy_state):
        member.save(buffer, exclude=_foreign_keys(member))
    buffer.seek(0)
    return buffer


@contextlib.contextmanager
def _acting_with(member: Any, policy_state: dict[str, th.Tensor]) -> Iterator[None]:
    """The member's policy holds ``policy_state`` inside the block, and its own parameters again after it."""
    saved = {name: value.clone() for name, value in member.policy.state_dict().items()}
    try:
        member.policy.load_state_dict(policy_state)
        yield
    finally:
        member.policy.load_state_dict(saved)


def write_policy_set(
    run_dir: str | os.PathLike, member: Any, entries: list[ArchiveEntry], replay: dict[str, Any], info: dict[str, Any]
) -> Path:
    """Write ``RUN_DIR/policy_set/``: ``policy_<k>.zip`` per archived policy and ``policy_set.json`` (the table),
    replacing the set written before as a whole (a new folder, then renamed).

    :param run_dir: the run directory
    :param member: a member of the population (class, spaces, hyperparameters of the zips)
    :param entries: the archive's entries
    :param replay: the archive's re-play (:meth:`~sb3_lemur.morld.reporting.FrontReporter.evaluate_archive`), or {}
    :param info: run facts for the table (env, algo, teacher names, ...)
    :return: the folder
    """
    final = Path(run_dir) / POLICY_SET_DIR
    tmp = final.with_name(f"{POLICY_SET_DIR}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    true = replay.get("front_returns") == "true"
    records = []
    for k, entry in enumerate(entries):
        name = f"policy_{k}.zip"
        load_with = save_policy(member, entry, tmp / name)
        records.append(
            PolicyRecord(
                file=name,
                load_with=load_with,
                weight=np.asarray(entry.weight, dtype=float).tolist(),
                member=int(entry.member),
                step=int(entry.step),
                learned_return=np.asarray(entry.evaluation).tolist(),
                replayed_learned_return=replay["learned_front"][k] if replay else None,
                true_return=replay["front"][k] if replay and true else None,
            ).__dict__  # fmt: skip
        )
    index = {
        "format": FORMAT_VERSION, **info, "front_returns": replay.get("front_returns", "learned"),
        "replay_episodes": replay.get("episodes"), "learned_return": "discounted learned returns, as archived",
        "policies": records,
    }  # fmt: skip
    write_atomically(tmp / INDEX_FILE, json.dumps(index, indent=2))
    old = final.with_name(f"{POLICY_SET_DIR}.old")
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        os.replace(final, old)
    os.replace(tmp, final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def read_policy_set(run_dir: str | os.PathLike) -> dict[str, Any]:
    """``RUN_DIR/policy_set/policy_set.json``.

    :param run_dir: the run directory
    :raises FileNotFoundError: when the run has no policy set written
    """
    path = Path(run_dir) / POLICY_SET_DIR / INDEX_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found")
    return json.loads(path.read_text())


def choose(policies: list[dict[str, Any]], weight: Any) -> int:
    """The index of the policy whose learned returns score best under ``weight`` (weighted sum).

    :param policies: the records of ``policy_set.json``
    :param weight: (m,) on the simplex
    :raises ValueError: for a weight of the wrong length or off the simplex
    """
    if not policies:
        raise ValueError("the policy set is empty: the run has archived no policy")
    m = len(policies[0]["learned_return"])
    w = check_weight(weight, expected_dim=m, name="weight")
    return int(np.argmax(np.asarray([p["learned_return"] for p in policies]) @ w))


__all__ = [
    "INDEX_FILE", "POLICY_SET_DIR", "PolicyRecord", "choose", "plain_sac", "policy_model", "read_policy_set", "save_policy",
    "write_policy_set",
]  # fmt: skip

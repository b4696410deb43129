"""The interface between reward sources and the replay buffer that relabels with them."""

from __future__ import annotations

from abc import ABC, abstractmethod

import torch as th


class TransitionReward(ABC):
    """A vector reward over transitions that the relabelling buffer evaluates at sample time.

    Learned reward models, the Oracle's ground-truth teacher utilities and the k-NN intrinsic reward all implement it,
    so every learner reads its rewards through exactly one path.

    Class attributes describe what the buffer may do with it:

    - ``uses_ground_truth``: the buffer passes the stored native rewards (only the Oracle and evaluation set it).
    - ``cacheable``: the output depends on the transition and ``version`` only, so the buffer caches it per
      transition and recomputes entries whose version is stale.
    - ``depends_on_weight``: the output also depends on the sampling member's weight (never cached).
    """

    uses_ground_truth: bool = False
    cacheable: bool = True
    depends_on_weight: bool = False

    def __init__(self) -> None:
        self.version = 0

    @property
    @abstractmethod
    def reward_dim(self) -> int:
        """m, the length of the vector reward."""

    def bump_version(self) -> None:
        """Mark every cached value produced by this reward as stale (call after each model update)."""
        self.version += 1

    @abstractmethod
    def __call__(
        self,
        observations: th.Tensor,
        actions: th.Tensor,
        next_observations: th.Tensor,
        native_rewards: th.Tensor | None = None,
        member_weights: th.Tensor | None = None,
    ) -> th.Tensor:
        """Vector rewards for a batch of N transitions.

        :param observations: (N, obs_dim)
        :param actions: (N, action_dim)
        :param next_observations: (N, obs_dim)
        :param native_rewards: (N, d), given only when ``uses_ground_truth``
        :param member_weights: (N, m) or (m,), given only when ``depends_on_weight``
        :return: (N, m) float tensor
        """

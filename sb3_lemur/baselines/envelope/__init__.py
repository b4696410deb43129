"""Envelope Q-learning (Yang et al., 2019), PbMORL's optimiser on discrete actions, split by job: ``policies``
(network and policies), ``algorithm`` (the SB3 algorithm; its module docstring has the update and our choices),
``population`` (what LEMUR's loop drives). Saved runs name these classes by this package's path (``envelope.py``
before it was split), so they stay importable from here."""

from sb3_lemur.baselines.envelope.algorithm import (
    EnvelopeQ,
    TransitionBatch,
    dirichlet_weights,
    envelope_target,
    homotopy_lambda,
)
from sb3_lemur.baselines.envelope.policies import (
    DISCRETE_ONLY_MESSAGE,
    EnvelopeQNetwork,
    EnvelopeQPolicy,
    MlpPolicy,
    WeightedEnvelopePolicy,
    check_discrete,
    greedy_under,
)
from sb3_lemur.baselines.envelope.population import EnvelopeMember, EnvelopePopulation

__all__ = [
    "DISCRETE_ONLY_MESSAGE",
    "TransitionBatch",
    "check_discrete",
    "EnvelopeMember",
    "EnvelopePopulation",
    "EnvelopeQ",
    "EnvelopeQNetwork",
    "EnvelopeQPolicy",
    "MlpPolicy",
    "WeightedEnvelopePolicy",
    "dirichlet_weights",
    "envelope_target",
    "greedy_under",
    "homotopy_lambda",
]

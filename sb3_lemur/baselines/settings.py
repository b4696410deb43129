"""Config sections of the baselines (``envelope``, ``ppo``, ``fpbrl``, ``moral`` in a zoo config block).

Defaults are the paper's (Appendix F, tables "Hyperparameters for the PbMORL and FPbRL baselines" and the two MORAL
tables) where it gives them; every other default is our choice and says so. They live here, apart from the algorithms,
and the registry of algorithms registers them (:data:`sb3_lemur.algorithms.BASELINE_SECTIONS`, with
:func:`sb3_lemur.config.register_section`): the core never imports a baseline.
"""

from __future__ import annotations

from dataclasses import field

from sb3_lemur.sections import section


@section("envelope")
class EnvelopeConfig:
    """Envelope Q-learning (Yang et al., 2019), PbMORL's optimiser on discrete-action envs.

    :param learning_rate: Adam learning rate of the Q-network (our choice: LEMUR's discrete member rate is too low for
        a value method trained from scratch)
    :param batch_size: transitions per gradient step
    :param learning_starts: transitions in the shared buffer before gradient steps start
    :param train_freq: env steps between gradient steps
    :param gradient_steps: gradient steps per training call
    :param target_update_interval: env steps between hard target-network updates
    :param n_weight_samples: N_w, preference weights sampled per batch for the envelope maximisation
    :param exploration_fraction: fraction of the MORL budget over which epsilon decays
    :param exploration_initial_eps: initial epsilon of epsilon-greedy collection
    :param exploration_final_eps: final epsilon
    :param homotopy_steps: gradient steps over which the loss moves from the vector loss L_A to the scalar loss L_B
        (Yang et al.'s homotopy optimisation: loss = (1 - lam) L_A + lam L_B, lam rising linearly from 0 to 1); 0 uses
        L_B from the start
    :param net_arch: hidden widths of the Q-network (input: observation and weight)
    """

    learning_rate: float = 3e-4
    batch_size: int = 256
    learning_starts: int = 1000
    train_freq: int = 1
    gradient_steps: int = 1
    target_update_interval: int = 500
    n_weight_samples: int = 16
    exploration_fraction: float = 0.2
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    homotopy_steps: int = 50_000
    net_arch: list[int] = field(default_factory=lambda: [256, 256])


@section("ppo")
class PPOConfig:
    """SB3 PPO, FPbRL's policy optimiser on continuous-action envs (the paper's FPbRL table).

    :param learning_rate: policy learning rate
    :param n_steps: env steps per rollout (policy-update iteration)
    :param n_minibatches: minibatches per epoch (SB3's ``batch_size = n_steps * n_envs / n_minibatches``)
    :param n_epochs: update epochs per rollout
    :param clip_range: PPO clip coefficient
    :param gae_lambda: GAE lambda
    :param ent_coef: entropy coefficient (our choice: SB3's default 0)
    :param net_arch: hidden widths of policy and value networks (our choice: LEMUR's member width)
    """

    learning_rate: float = 3e-4
    n_steps: int = 2048
    n_minibatches: int = 32
    n_epochs: int = 10
    clip_range: float = 0.2
    gae_lambda: float = 0.95
    ent_coef: float = 0.0
    net_arch: list[int] = field(default_factory=lambda: [256, 256])

    def __post_init__(self) -> None:
        for name in ("n_steps", "n_minibatches", "n_epochs"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"ppo.{name} must be a positive integer, got {getattr(self, name)!r}")
        if not (self.learning_rate > 0 and self.clip_range > 0 and self.ent_coef >= 0):
            raise ValueError("ppo.learning_rate and ppo.clip_range must be positive and ppo.ent_coef non-negative")
        if not 0.0 <= self.gae_lambda <= 1.0:
            raise ValueError(f"ppo.gae_lambda must lie in [0, 1], got {self.gae_lambda}")


@section("fpbrl")
class FPbRLConfig:
    """FPbRL (Siddique et al., 2023): GGF welfare reward model and worst-off-first scalarisation.

    :param ggf_weights: decreasing GGF weights over the sorted utilities (worst first), one per teacher; None uses
        w_i proportional to 1 / 2^i (our choice; any strictly decreasing positive vector is a GGF)
    :param return_decay: decay of the running per-objective return estimate that orders the objectives
        (estimate <- decay * estimate + (1 - decay) * new episode return; our choice)
    """

    ggf_weights: list[float] | None = None
    return_decay: float = 0.9

    def __post_init__(self) -> None:
        if not 0.0 <= self.return_decay < 1.0:
            raise ValueError(f"fpbrl.return_decay must lie in [0, 1), got {self.return_decay}")
        if self.ggf_weights is not None:
            weights = [float(w) for w in self.ggf_weights]
            if not weights or min(weights) <= 0 or any(b >= a for a, b in zip(weights, weights[1:])):
                raise ValueError(
                    f"fpbrl.ggf_weights {weights} must be positive and strictly decreasing (worst-off objective first)"
                )
            self.ggf_weights = weights


@section("moral")
class MORALConfig:
    """MORAL (Peschl et al., 2021) as the paper runs it: experts, AIRL per teacher, active BT weight posterior, one SAC.

    :param expert_steps: SAC steps per expert (on its teacher's ground-truth utility)
    :param expert_learning_starts: expert SAC ``learning_starts``
    :param expert_batch_size: expert SAC batch size
    :param expert_learning_rate: expert policy and Q learning rate
    :param expert_buffer_size: expert replay capacity
    :param expert_ent_coef: expert entropy coefficient alpha
    :param expert_tau: expert target smoothing
    :param expert_net_arch: expert hidden widths
    :param demo_episodes: demonstration episodes per expert
    :param demo_deterministic: demonstrate with the expert's mode instead of sampling its policy (our choice: sample,
        since AIRL matches the expert's max-entropy policy, not a deterministic one)
    :param airl_hidden: hidden width of the AIRL reward g(s) and shaping h(s) networks
    :param airl_generator_steps: env steps of the live AIRL generator per teacher
    :param airl_disc_update_interval: generator env steps between discriminator updates
    :param airl_disc_epochs: discriminator passes per update over the transitions collected since the last one (our
        choice: one pass is only interval / batch gradient steps, too few for the discriminator to separate the
        classes on mo-two-goal-point; 10 does)
    :param airl_disc_batch: generator transitions per discriminator minibatch, paired with as many expert ones (our
        choice: the generator's batch size)
    :param airl_learning_rate: discriminator Adam learning rate (our choice, Fu et al.'s order of magnitude)
    :param airl_generator_buffer: generator replay capacity
    :param airl_generator_batch: generator batch size
    :param airl_generator_learning_starts: generator SAC ``learning_starts`` (our choice: the expert's); the generator
        otherwise uses the expert's learning rate and tau, and a learned entropy coefficient
    :param airl_generator_net_arch: generator hidden widths
    :param sac_learning_rate: stage-2 SAC policy and Q learning rate (Appendix F's MORAL stage-2 table; LEMUR's
        ``member`` section is not used, beyond gamma and the network)
    :param sac_batch_size: stage-2 SAC batch size (the same table)
    :param active_queries: volume-removal queries over the whole run (all teachers together)
    :param query_interval: MORL env steps between queries
    :param candidate_pairs: segment pairs scored per query; the volume-removal best one is asked (our choice)
    :param posterior_particles: particles of the weight posterior on the simplex (our choice)
    :param bt_beta: Bradley-Terry rationality of the posterior's likelihood (our choice)
    """

    expert_steps: int = 1_000_000
    expert_learning_starts: int = 10_000
    expert_batch_size: int = 256
    expert_learning_rate: float = 3e-4
    expert_buffer_size: int = 1_000_000
    expert_ent_coef: float = 0.2
    expert_tau: float = 0.005
    expert_net_arch: list[int] = field(default_factory=lambda: [256, 256])
    demo_episodes: int = 50
    demo_deterministic: bool = False
    airl_hidden: int = 32
    airl_generator_steps: int = 200_000
    airl_disc_update_interval: int = 1024
    airl_disc_epochs: int = 10
    airl_disc_batch: int = 256
    airl_learning_rate: float = 3e-4
    airl_generator_buffer: int = 300_000
    airl_generator_batch: int = 256
    airl_generator_learning_starts: int = 10_000
    airl_generator_net_arch: list[int] = field(default_factory=lambda: [256, 256])
    sac_learning_rate: float = 3e-4
    sac_batch_size: int = 256
    active_queries: int = 5000
    query_interval: int = 200
    candidate_pairs: int = 64
    posterior_particles: int = 2000
    bt_beta: float = 1.0

    def __post_init__(self) -> None:
        positive = ("expert_steps", "expert_batch_size", "expert_buffer_size", "demo_episodes", "airl_hidden",
                    "airl_generator_steps", "airl_disc_update_interval", "airl_disc_epochs", "airl_disc_batch",
                    "airl_generator_buffer", "airl_generator_batch", "query_interval", "candidate_pairs",
                    "posterior_particles")  # fmt: skip
        for name in positive:
            if getattr(self, name) < 1:
                raise ValueError(f"moral.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("expert_learning_starts", "airl_generator_learning_starts", "active_queries"):
            if getattr(self, name) < 0:
                raise ValueError(f"moral.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("expert_learning_rate", "expert_ent_coef", "expert_tau", "airl_learning_rate", "bt_beta"):
            if not getattr(self, name) > 0:
                raise ValueError(f"moral.{name} must be > 0, got {getattr(self, name)}")


__all__ = ["EnvelopeConfig", "FPbRLConfig", "MORALConfig", "PPOConfig"]

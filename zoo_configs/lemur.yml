# LEMUR hyperparameters, rl-zoo style: one block per env id, `default` shared through a YAML anchor.
# Paper values (Appendix E, Tables "Exploration and Reward Learning" and "Multi-Objective Policy Optimization") unless a
# comment says otherwise. `python -m sb3_lemur.train --algo lemur --env ENV` reads the env's block; -params overrides.
default: &default
  n_timesteps: !!float 7.5e5        # MORL-stage env steps
  explorer_steps: !!float 1e5
  buffer_size: !!float 1e6
  segment_length: 50                # H
  queries_per_session: 300          # M per teacher and session
  total_queries: 3900               # per-teacher budget: Figure 3's default (13 sessions of M = 300)
  feedback_interval: 60000          # K: 13 sessions at MORL steps 0, 60k, ..., 720k of 7.5e5 (sb3_lemur/preferences/schedule.py)
  query_sampler: uniform
  eval_episodes: 5                  # deterministic episodes per member and evaluation (MetaWorld: each draws a task variation)
  checkpoint_freq: 50000
  explorer:
    learning_rate: !!float 3e-4
    batch_size: 128
  reward_model:
    kind: weight_conditioned
    hidden_sizes: [256, 256]
    learning_rate: !!float 2.5e-4
    batch_size: 64
    kappa: 30.0
    epochs_first: 100
    epochs_update: 30
  population: &population
    pop_size: 6
    exchange_every: 10000
    update_passes: 10
    neighborhood_size: 2
    weight_adaptation: psa
    delta: 0.1
    transfer: true
    shared_buffer: true
    relabel: true
    scalarization: ws
    engine: sequential              # or batched: all members act at once and learn in one fused update (docs/guide/morld.md)
  # Not the paper's table (lr 3e-4 / Q lr 3e-4, batch 1024): with those members no policy learns to run on
  # MO-HalfCheetah at 60k env steps; with these, the population matches morl-baselines' MO-SAC per env step
  # (bench/sample_efficiency.py; docs/benchmarks.md). The paper's values: -conf zoo_configs/paper/lemur.yml.
  member:
    learning_rate: !!float 3e-4
    critic_learning_rate: !!float 1e-3     # MO-SAC's q_lr
    ent_coef_learning_rate: !!float 1e-3   # MO-SAC tunes the entropy coefficient with q_lr
    network_init: mo_sac                   # orthogonal layers, zero biases, first policies at log-std -1.5
    batch_size: 256
    gamma: 0.99
    target_entropy_scale: null             # SB3's "auto" = -action_dim, as MO-SAC (and the paper's 0.3 on Box actions)
    net_arch: [256, 256]

mo-halfcheetah-v5:
  <<: *default
  # Not the paper's uniform queries: half of each session's segments from the 10k most recent transitions, and the
  # pairs the model disagrees on most from a pool of 10 x M. With uniform queries teacher B's model never learns what
  # running is worth (docs/query-coverage.md, docs/deviations.md). The paper's reading: -conf zoo_configs/paper/lemur.yml.
  query_sampler: disagreement
  query_source: mixture
  query_recent_steps: 10000
  query_recent_share: 0.5
  # Not the paper's sequential turns after the first iteration: the first iteration is the sequential engine's own six
  # turns, then all members act at once and learn in one fused update (docs/guide/morld.md). With LEMUR (7 seeds) and
  # the Oracle (3 seeds) as much per env step as the sequential engine, in less wall time (docs/results.md).
  population: {<<: *population, engine: batched, warmup_turns: 6, warmup_engine: sequential}
  teachers:
    - {name: A, weights: [0.6, 0.4]}
    - {name: B, weights: [0.4, 0.6]}
  ref_point: [-950.0, -1310.0]      # the rule (docs/guide/environments.md): random policy, 20 episodes: mean -844 / -1229, std 52 / 36

mo-hopper-v5:
  <<: *default
  explorer_steps: !!float 8e4
  queries_per_session: 500
  total_queries: 6500               # 13 sessions of M = 500 (the paper states 3900 = 13 x 300 for MO-Cheetah only); K = 60k
  reward_model: {kind: weight_conditioned, hidden_sizes: [256, 256], learning_rate: !!float 3e-4, batch_size: 64, kappa: 30.0, epochs_first: 100, epochs_update: 30}
  member: {learning_rate: !!float 3e-4, critic_learning_rate: !!float 1e-4, batch_size: 1024, gamma: 0.99, target_entropy_scale: 0.3, net_arch: [256, 256]}
  teachers:
    - {name: A, weights: [0.8, 0.1, 0.1]}
    - {name: B, weights: [0.3, 0.5, 0.2]}
  ref_point: [-30.0, -10.0]         # the rule (docs/guide/environments.md): random policy, 20 episodes: mean 21.5 / 16.2, std 22.2 / 11.7

mo-lunar-lander-v3:
  <<: *default
  n_timesteps: !!float 1e5
  explorer_steps: !!float 5e4
  queries_per_session: 200
  total_queries: 2600               # 13 sessions of M = 200
  feedback_interval: 5000           # K: 13 sessions at 0, 5k, ..., 60k of 1e5 (a turn is 5000 steps, so K is a multiple)
  reward_model: {kind: weight_conditioned, hidden_sizes: [256, 256], learning_rate: !!float 5e-4, batch_size: 64, kappa: 30.0, epochs_first: 100, epochs_update: 30}
  population: {pop_size: 6, exchange_every: 5000, update_passes: 10, neighborhood_size: 2, weight_adaptation: psa, delta: 0.1, transfer: true, shared_buffer: true, relabel: true, scalarization: ws}
  member: {learning_rate: !!float 5e-5, batch_size: 512, gamma: 0.99, target_entropy_scale: 0.3, net_arch: [256, 256]}   # discrete SAC: one learning rate
  # MO-Gymnasium's objective order is [landing/crash, shaping, main-engine fuel, side-engine fuel]; the paper lists
  # [shaping, main, side, landing]. The weights are the paper's, applied in MO-Gymnasium's order (docs/guide/environments.md).
  teachers:
    - {name: A, weights: [0.6, 0.3, 0.05, 0.05]}
    - {name: B, weights: [0.6, 0.05, 0.3, 0.05]}
  ref_point: [-190.0, -100.0]       # the rule (docs/guide/environments.md): random policy, 20 episodes: mean -82.8 / -73.1, std 48.9 / 9.1
  # The MORL-Generalization benchmark's point for this env (its scripts/lunarlander/*.sh, --ref-point), in the native
  # objectives [landing, shaping, main, side]: the point the paper names; results.json scores native returns there too.
  native_ref_point: [-101.0, -1001.0, -101.0, -101.0]

mo-metaworld-drawer-close-v3:
  <<: *default
  n_timesteps: !!float 5e5
  feedback_interval: 40000          # K: 13 sessions of M = 300 (3900 labels) at 0, 40k, ..., 480k of 5e5
  reward_model: {kind: weight_conditioned, hidden_sizes: [256, 256], learning_rate: !!float 1.5e-4, batch_size: 64, kappa: 30.0, epochs_first: 100, epochs_update: 30}
  member: {learning_rate: !!float 1e-4, critic_learning_rate: !!float 1e-4, batch_size: 512, gamma: 0.99, target_entropy_scale: 0.3, net_arch: [256, 256]}
  teachers:
    - {name: A, weights: [0.6, 0.4]}
    - {name: B, weights: [0.4, 0.6]}
  ref_point: [-100.0, -100.0]       # our choice: below a random policy's teacher returns (5 episodes: -40 to 480)

# The small shipped env: a real two-teacher trade-off in a couple of minutes on 2 CPU cores.
mo-two-goal-point-v0: &two_goal_point
  <<: *default
  n_timesteps: 6000
  explorer_steps: 2000
  buffer_size: 20000
  segment_length: 25
  queries_per_session: 100
  total_queries: 300
  feedback_interval: 2000
  checkpoint_freq: 2000
  eval_episodes: 1                  # a start within +-0.05 of a fixed point: one deterministic episode per member (kept fast)
  explorer: {learning_rate: !!float 1e-3, batch_size: 64, learning_starts: 200, net_arch: [64, 64]}
  reward_model: {kind: weight_conditioned, hidden_sizes: [64, 64], learning_rate: !!float 1e-3, batch_size: 64, kappa: 30.0, epochs_first: 50, epochs_update: 20}
  # Not the paper's sequential turns after the first iteration (3 solo turns): all members act at once and learn in
  # one fused update, as much per env step in about 0.65 of the wall time (experiments/engine_shipped.yml, 5 seeds).
  population: &two_goal_population {pop_size: 3, exchange_every: 1000, update_passes: 10, neighborhood_size: 2, weight_adaptation: psa, delta: 0.1, transfer: true, shared_buffer: true, relabel: true, scalarization: ws, engine: batched, warmup_turns: 3}
  member: {learning_rate: !!float 1e-3, batch_size: 128, gamma: 0.99, net_arch: [64, 64]}
  teachers:
    - {name: A, weights: [0.8, 0.2]}
    - {name: B, weights: [0.2, 0.8]}
  ref_point: [-200.0, -200.0]       # our choice: about a random policy's teacher returns (5 episodes: -219 to -122)

# Its discrete-action twin (9 velocities): SAC-discrete members, for the discrete paths (Envelope, SAC-discrete) in tests.
mo-two-goal-point-discrete-v0:
  <<: *two_goal_point
  population: {<<: *two_goal_population, engine: sequential}   # the fused update is for Box actions

n_timesteps: 60000
explorer_steps: 8000
buffer_size: 1000000
segment_length: 50
pad_terminations: true
max_padded_share: 0.35
queries_per_session: 240
total_queries: 1200
feedback_interval: 60000
feedback_steps:
- 0
- 10000
- 25000
- 40000
- 50000
query_sampler: disagreement
query_source: mixture
query_recent_steps: 10000
query_recent_share: 0.5
relabel_all: false
eval_episodes: 5
checkpoint_freq: 5000
ref_point:
- -950.0
- -1310.0
native_ref_point: null
n_envs: 1
env_kwargs: {}
device: auto
teachers:
- name: A
  weights:
  - 0.6
  - 0.4
  preset: oracle
  eps: null
  start_step: 0
  schedule: []
  scale: 1.0
  kind: scripted
  answers_at: asked
- name: B
  weights:
  - 0.4
  - 0.6
  preset: oracle
  eps: null
  start_step: 0
  schedule: []
  scale: 1.0
  kind: scripted
  answers_at: asked
reward_model:
  kind: weight_conditioned
  hidden_sizes:
  - 256
  - 256
  learning_rate: 0.00025
  batch_size: 64
  kappa: 30.0
  label_weights: dirichlet
  ensemble_size: 3
  conditioning: anchor
  normalize_inputs: true
  use_next_obs: true
  weight_decay: 0.0
  epochs_first: 100
  epochs_update: 30
  absorbing: true
  absorbing_reward: constant
  absorbing_learning_rate_scale: 1000.0
  validation_fraction: 0.0
  early_stopping_patience: 0
population:
  pop_size: 6
  exchange_every: 5000
  update_passes: 10
  neighborhood_size: 2
  weight_adaptation: psa
  delta: 0.1
  transfer: true
  shared_buffer: true
  relabel: true
  scalarization: ws
  engine: batched
  transfer_rule: morld
  archive_size: null
  archive_episodes: null
  warmup_turns: 3
  warmup_engine: sequential
member:
  learning_rate: 0.0003
  critic_learning_rate: 0.001
  ent_coef_learning_rate: 0.001
  actor_update_freq: 1
  vector_critic: false
  network_init: mo_sac
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  learning_starts: 0
  train_freq: 1
  gradient_steps: 1
  target_entropy_scale: null
  target_entropy_convention: morl_generalization
  net_arch:
  - 256
  - 256
explorer:
  learning_rate: 0.0003
  batch_size: 128
  learning_starts: 1000
  k: 5
  log_distance: false
  max_reference: 10000
  net_arch:
  - 256
  - 256
human:
  host: 127.0.0.1
  port: 0
  refit_labels: 10
  lease_timeout_s: 300.0
  min_view_s: 1.0
  show_model: false
  task: ''
  legend: ''
  render_ahead: 8
  render_process: true
  fps: 15
  frame_size: 256
  frame_stride: 1
  shadows: false
  reflections: false
  overlay: true
envelope:
  learning_rate: 0.0003
  batch_size: 256
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  target_update_interval: 500
  n_weight_samples: 16
  exploration_fraction: 0.2
  exploration_initial_eps: 1.0
  exploration_final_eps: 0.05
  homotopy_steps: 50000
  net_arch:
  - 256
  - 256
ppo:
  learning_rate: 0.0003
  n_steps: 2048
  n_minibatches: 32
  n_epochs: 10
  clip_range: 0.2
  gae_lambda: 0.95
  ent_coef: 0.0
  net_arch:
  - 256
  - 256
fpbrl:
  ggf_weights: null
  return_decay: 0.9
moral:
  expert_steps: 1000000
  expert_learning_starts: 10000
  expert_batch_size: 256
  expert_learning_rate: 0.0003
  expert_buffer_size: 1000000
  expert_ent_coef: 0.2
  expert_tau: 0.005
  expert_net_arch:
  - 256
  - 256
  demo_episodes: 50
  demo_deterministic: false
  airl_hidden: 32
  airl_generator_steps: 200000
  airl_disc_update_interval: 1024
  airl_disc_epochs: 10
  airl_disc_batch: 256
  airl_learning_rate: 0.0003
  airl_generator_buffer: 300000
  airl_generator_batch: 256
  airl_generator_learning_starts: 10000
  airl_generator_net_arch:
  - 256
  - 256
  sac_learning_rate: 0.0003
  sac_batch_size: 256
  active_queries: 5000
  query_interval: 200
  candidate_pairs: 64
  posterior_particles: 2000
  bt_beta: 1.0

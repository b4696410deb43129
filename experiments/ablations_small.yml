# Every MO-Cheetah ablation (mo-halfcheetah-v5) of experiments/ablation_<family>.yml at a small budget, 1 seed: a smoke
# test of the whole grid (a few minutes per run on a CPU), not the paper's numbers. Each run's params start with
# the small budget (later overrides win), then the ablation's own keys:
#
#   "n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000",
#   "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000"
#
# (a key the ablation sets itself is left out of the prefix). Budget-tied keys are scaled with it: the small budget
# has 3 sessions (steps 0, 5000, 10000) instead of 13, so query_budget keeps the paper's M per arm (20/100/200/300/400)
# and spends 60/300/600/900/1200 queries (3 sessions of M); teacher C joins at
# step 10000 of 20000 (paper: 400000 of 750000); teacher A's weights change at step 5000 of 20000 (paper: 200000
# of 750000). Run names are <family>.<run>.
#
#   python -m sb3_lemur.experiment experiments/ablations_small.yml --max-procs 4
#   python -m sb3_lemur.report logs/ablations_small
log_dir: logs/ablations_small
seeds: [0]
threads_per_run: 1
runs:
  # components
  - {name: components.lemur, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000"]}
  - {name: components.no_shared_buffer, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "population.shared_buffer:false", "population.engine:sequential"]}
  - {name: components.no_relabel, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "population.relabel:false"]}
  - {name: components.no_pretraining, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "explorer_steps:0"]}
  # label_noise
  - {name: label_noise.eps_0.00, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4], eps: 0.0}, {name: B, weights: [0.4, 0.6], eps: 0.0}]"]}
  - {name: label_noise.eps_0.05, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4], eps: 0.05}, {name: B, weights: [0.4, 0.6], eps: 0.05}]"]}
  - {name: label_noise.eps_0.10, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4], eps: 0.1}, {name: B, weights: [0.4, 0.6], eps: 0.1}]"]}
  - {name: label_noise.eps_0.15, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4], eps: 0.15}, {name: B, weights: [0.4, 0.6], eps: 0.15}]"]}
  # query_budget
  - {name: query_budget.queries_60, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "member.batch_size:256", "checkpoint_freq:5000", "total_queries:60", "queries_per_session:20"]}
  - {name: query_budget.queries_300, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "member.batch_size:256", "checkpoint_freq:5000", "total_queries:300", "queries_per_session:100"]}
  - {name: query_budget.queries_600, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "member.batch_size:256", "checkpoint_freq:5000", "total_queries:600", "queries_per_session:200"]}
  - {name: query_budget.queries_900, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "member.batch_size:256", "checkpoint_freq:5000", "total_queries:900", "queries_per_session:300"]}
  - {name: query_budget.queries_1200, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "member.batch_size:256", "checkpoint_freq:5000", "total_queries:1200", "queries_per_session:400"]}
  # query_length
  - {name: query_length.segment_50, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "segment_length:50"]}
  - {name: query_length.segment_35, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "segment_length:35"]}
  - {name: query_length.segment_1, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "segment_length:1"]}
  # query_sampling
  - {name: query_sampling.sampler_uniform, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "query_sampler:uniform"]}
  - {name: query_sampling.sampler_entropy, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "query_sampler:entropy"]}
  # reward_model
  - {name: reward_model.rm_weight_conditioned, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "reward_model.kind:weight_conditioned"]}
  - {name: reward_model.rm_ensemble, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "reward_model.kind:ensemble"]}
  # conflict
  - {name: conflict.medium_lemur, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4]}, {name: B, weights: [0.4, 0.6]}]"]}
  - {name: conflict.medium_oracle, algo: oracle, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4]}, {name: B, weights: [0.4, 0.6]}]"]}
  - {name: conflict.hard_lemur, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.75, 0.25]}, {name: B, weights: [0.25, 0.75]}]"]}
  - {name: conflict.hard_oracle, algo: oracle, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.75, 0.25]}, {name: B, weights: [0.25, 0.75]}]"]}
  - {name: conflict.harder_lemur, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.9, 0.1]}, {name: B, weights: [0.1, 0.9]}]"]}
  - {name: conflict.harder_oracle, algo: oracle, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.9, 0.1]}, {name: B, weights: [0.1, 0.9]}]"]}
  # overlapping
  - {name: overlapping.overlap_lemur, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.55, 0.45]}, {name: B, weights: [0.45, 0.55]}]"]}
  - {name: overlapping.overlap_oracle, algo: oracle, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.55, 0.45]}, {name: B, weights: [0.45, 0.55]}]"]}
  # more_teachers
  - {name: more_teachers.teachers_3, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4]}, {name: B, weights: [0.4, 0.6]}, {name: C, weights: [0.5, 0.5]}]", "ref_point:[-300.0, -300.0, -300.0]"]}
  - {name: more_teachers.teachers_4, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4]}, {name: B, weights: [0.4, 0.6]}, {name: C, weights: [0.5, 0.5]}, {name: D, weights: [0.8, 0.2]}]", "ref_point:[-300.0, -300.0, -300.0, -300.0]"]}
  # teacher_added
  - {name: teacher_added.teacher_added, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4]}, {name: B, weights: [0.4, 0.6]}, {name: C, weights: [0.5, 0.5], start_step: 10000}]", "ref_point:[-300.0, -300.0, -300.0]"]}
  # nonstationary
  - {name: nonstationary.nonstationary, algo: lemur, env: mo-halfcheetah-v5, params: ["n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000", "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000", "teachers:[{name: A, weights: [0.6, 0.4], schedule: [[5000, [0.3, 0.7]]]}, {name: B, weights: [0.4, 0.6]}]"]}

# Episodes that end early (issue 15): LEMUR with segments padded by the absorbing state after a termination and the
# shifted vector reward (the defaults), against the Oracle, on MO-Hopper and MO-LunarLander at budgets that fit 2
# CPU cores shared with about 6 other jobs (load average 10-12 while these ran). Figures: docs/termination.md.
#
#   nice -n 5 python -m sb3_lemur.experiment experiments/termination.yml --max-procs 4
#   python -m sb3_lemur.report logs/termination -o logs/termination/report.md
#
# Budgets (the issue asked for about 50k env steps on MO-Hopper; that did not fit this session's machine):
# MO-Hopper: 2k pre-training + 8k MORL env steps (10k in all), 4 members, member batch 256, turns of 1000 steps,
# 2 feedback sessions of 200 queries per teacher (400 labels each), H = 50, reward-model epochs 50 first / 20 updates.
# MO-LunarLander: 1k pre-training + 5k MORL steps, 4 members, batch 256, turns of 1000 steps, 2 sessions of 100 queries
# (200 labels), the same epochs. Everything else: zoo_configs/lemur.yml.
log_dir: logs/termination
seeds: [0, 1]
threads_per_run: 1
runs:
  - name: hopper_lemur
    algo: lemur
    env: mo-hopper-v5
    params: &hopper ["explorer_steps:2000", "explorer.learning_starts:500", "n_timesteps:8000", "population.pop_size:4", "population.exchange_every:1000", "member.batch_size:256", "queries_per_session:200", "total_queries:400", "feedback_interval:4000", "reward_model.epochs_first:50", "reward_model.epochs_update:20", "checkpoint_freq:2000"]
  - {name: hopper_oracle, algo: oracle, env: mo-hopper-v5, params: *hopper}
  - name: lunar_lemur
    algo: lemur
    env: mo-lunar-lander-v3
    params: &lunar ["explorer_steps:1000", "explorer.learning_starts:500", "n_timesteps:5000", "population.pop_size:4", "population.exchange_every:1000", "member.batch_size:256", "queries_per_session:100", "total_queries:200", "feedback_interval:2500", "reward_model.epochs_first:50", "reward_model.epochs_update:20", "checkpoint_freq:2000"]
  - {name: lunar_oracle, algo: oracle, env: mo-lunar-lander-v3, params: *lunar}

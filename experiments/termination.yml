# Episodes that end early (issue 15): LEMUR with segments padded by the absorbing state after a termination and the
# shifted vector reward (the defaults), against the Oracle, on MO-Hopper and MO-LunarLander at budgets that fit 2
# shared CPU cores. Figures: docs/termination.md.
#
#   nice -n 5 python -m sb3_lemur.experiment experiments/termination.yml --max-procs 2
#   python -m sb3_lemur.report logs/termination -o logs/termination/report.md
#   python -m sb3_lemur.plot logs/termination/<name>/ -o docs/termination
#
# Budgets. MO-Hopper: 10k pre-training + 40k MORL env steps (50k in all), 6 members, member batch 256, turns of
# 2500 steps, 4 feedback sessions of 300 queries per teacher (1200 labels each), H = 50. MO-LunarLander: 5k
# pre-training + 15k MORL steps, 6 members, batch 256, turns of 2500 steps, 3 sessions of 200 queries (600 labels).
# Everything else: zoo_configs/lemur.yml.
log_dir: logs/termination
threads_per_run: 1
seeds: [0, 1]
runs:
  - name: hopper_lemur
    algo: lemur
    env: mo-hopper-v5
    params: &hopper ["explorer_steps:10000", "n_timesteps:40000", "population.exchange_every:2500", "member.batch_size:256", "queries_per_session:300", "total_queries:1200", "feedback_interval:10000", "checkpoint_freq:10000"]
  - {name: hopper_oracle, algo: oracle, env: mo-hopper-v5, params: *hopper}
  - name: lunar_lemur
    algo: lemur
    env: mo-lunar-lander-v3
    params: &lunar ["explorer_steps:5000", "n_timesteps:15000", "population.exchange_every:2500", "member.batch_size:256", "queries_per_session:200", "total_queries:600", "feedback_interval:5000", "checkpoint_freq:5000"]
  - {name: lunar_oracle, algo: oracle, env: mo-lunar-lander-v3, params: *lunar}

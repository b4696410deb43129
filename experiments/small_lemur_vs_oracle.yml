# LEMUR against its upper bound, the Oracle (the same pipeline trained on the teachers' true utilities), on the
# shipped two-goal point env: 2 seeds each, a budget that runs in a few minutes on a laptop CPU.
#
#   python -m sb3_lemur.experiment experiments/small_lemur_vs_oracle.yml --max-procs 2
#   python -m sb3_lemur.report logs/small_lemur_vs_oracle
#
# Runs land in logs/small_lemur_vs_oracle/<name>/seed_<s>/<algo>/mo-two-goal-point-v0_1/. Invoking the runner again
# skips finished runs and resumes killed ones from their checkpoints.
log_dir: logs/small_lemur_vs_oracle
seeds: [0, 1]
threads_per_run: 1
runs:
  - {name: lemur, algo: lemur, env: mo-two-goal-point-v0, params: ["n_timesteps:3000", "explorer_steps:1000"]}
  - {name: oracle, algo: oracle, env: mo-two-goal-point-v0, params: ["n_timesteps:3000", "explorer_steps:1000"]}

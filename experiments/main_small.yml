# The paper's main comparison (LEMUR, the Oracle and the baselines of Appendix F) on the shipped two-goal point env, at
# its zoo budget (2000 pre-training steps, 6000 MORL steps, 300 queries per teacher): each run takes about a minute on one
# CPU core. 5 seeds.
#
#   python -m sb3_lemur.experiment experiments/main_small.yml --max-procs 2
#   python -m sb3_lemur.report logs/main_small -o docs/results_small
#
# Rerunning skips finished runs and resumes killed ones.
log_dir: logs/main_small
seeds: [0, 1, 2, 3, 4]
threads_per_run: 1
runs:
  - {name: lemur, algo: lemur, env: mo-two-goal-point-v0}
  - {name: oracle, algo: oracle, env: mo-two-goal-point-v0}
  - {name: utilitarian, algo: utilitarian, env: mo-two-goal-point-v0}
  - {name: naive, algo: naive, env: mo-two-goal-point-v0}
  - {name: pbmorl_naive, algo: pbmorl_naive, env: mo-two-goal-point-v0}
  - {name: pbmorl_utilitarian, algo: pbmorl_utilitarian, env: mo-two-goal-point-v0}
  - {name: fpbrl, algo: fpbrl, env: mo-two-goal-point-v0}
  - {name: moral, algo: moral, env: mo-two-goal-point-v0}

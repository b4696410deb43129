# Does the population catch up with one SAC when the budget grows? On mo-halfcheetah-v5 at 8k pre-training + 60k MORL
# env steps, Utilitarian (one SAC on the mean of the per-teacher learned rewards) scores above the 6-member Oracle (0.59
# of it) and level with the 3-member Oracle (1.02). This file runs LEMUR and the Oracle with 3 members, and Utilitarian,
# at 2.5x the MORL steps (150k), with the settings of experiments/evidence_cheetah_members3.yml otherwise: the zoo
# block's query settings, 1200 labels per teacher in 5 sessions of M = 240 at that file's schedule scaled by 2.5 (MORL
# steps 0, 25k, 65k, 100k and 125k, on turn boundaries), turns of 5000 steps, the sequential engine. The Oracle asks no
# queries, so the query keys change nothing for it. Results: docs/results.md, files under
# docs/evidence/mo-halfcheetah-v5/members3/budget/runs/<name>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/cheetah_budget.yml --max-procs 2   # resumes; skips finished runs
log_dir: logs/cheetah_budget
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur_150k
    algo: lemur
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:150000",
                     "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
                     "feedback_steps:[0, 25000, 65000, 100000, 125000]", "checkpoint_freq:5000",
                     "population.engine:sequential", "population.pop_size:3"]
  - {name: oracle_150k, algo: oracle, env: mo-halfcheetah-v5, params: *budget}
  - {name: utilitarian_150k, algo: utilitarian, env: mo-halfcheetah-v5, params: *budget}

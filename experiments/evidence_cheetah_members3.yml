# Evidence on the paper's mo-halfcheetah-v5 with 3 members instead of the paper's 6: LEMUR, the Oracle and LEMUR with
# the ensemble reward model, 3 seeds each, at the budget and query settings of experiments/evidence_cheetah_queries.yml
# (8k pre-training + 60k MORL env steps, turns of 5000 steps, 5 sessions of M = 240 at MORL steps 0, 10k, 25k, 40k and
# 50k, 1200 labels per teacher, H = 50, the sequential engine). At 60k env steps each of 6 members gets about 10k of
# its own steps and one SAC on the mean learned reward (Utilitarian, whose runs there are this budget's too) scores
# above both 6-member populations; with 3 members each gets twice as many. Results: docs/results.md, files under
# docs/evidence/mo-halfcheetah-v5/members3/runs/ (LEMUR and the Oracle; the lemur_ensemble entry is not run yet).
#
#   python -m sb3_lemur.experiment experiments/evidence_cheetah_members3.yml --max-procs 2   # resumes; skips finished runs
#   python -m sb3_lemur.report docs/evidence/mo-halfcheetah-v5/members3/runs -o docs/evidence/mo-halfcheetah-v5/members3/report.md
log_dir: logs/evidence_cheetah_members3
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
                     "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
                     "population.engine:sequential", "population.pop_size:3"]
  - {name: oracle, algo: oracle, env: mo-halfcheetah-v5, params: *budget}
  - name: lemur_ensemble
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:sequential", "population.pop_size:3", "reward_model.kind:ensemble"]

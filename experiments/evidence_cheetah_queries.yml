# Evidence on the paper's mo-halfcheetah-v5 with the query settings docs/query-coverage.md recommends: LEMUR, the
# Oracle, Utilitarian and LEMUR with the ensemble reward model, 3 seeds each, at the budget of
# experiments/evidence_cheetah.yml (8k pre-training + 60k MORL env steps, 6 members, turns of 5000 steps, 1200 labels
# per teacher, H = 50). Seed 0 of LEMUR and the Oracle has run (docs/results.md); the rest has not.
#
#   python -m sb3_lemur.experiment experiments/evidence_cheetah_queries.yml --max-procs 1     # resumes; skips finished runs
#   python -m sb3_lemur.report logs/evidence_cheetah_queries -o docs/results_cheetah_queries/report.md
#
# What differs from evidence_cheetah.yml (both off in the shipped defaults, which keep the paper's reading):
# - the same 1200 labels asked earlier: 5 sessions of M = 240 at MORL steps 0, 5k, 10k, 20k, 40k (feedback_steps) in
#   place of 4 of 300 at 0, 15k, 30k, 45k;
# - half of each session's segments from the 10k most recent transitions (query_source: mixture, the current
#   members' data, policy-aligned as in QPA), half uniform over the whole buffer (the paper).
# Every method gets the same budget; the Oracle asks no queries, so the query keys change nothing for it.
log_dir: logs/evidence_cheetah_queries
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
                     "feedback_steps:[0, 5000, 10000, 20000, 40000]", "query_source:mixture",
                     "query_recent_steps:10000", "query_recent_share:0.5", "checkpoint_freq:5000"]
  - {name: oracle, algo: oracle, env: mo-halfcheetah-v5, params: *budget}
  - {name: utilitarian, algo: utilitarian, env: mo-halfcheetah-v5, params: *budget}
  - name: lemur_ensemble
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 5000, 10000, 20000, 40000]", "query_source:mixture",
             "query_recent_steps:10000", "query_recent_share:0.5", "checkpoint_freq:5000", "reward_model.kind:ensemble"]

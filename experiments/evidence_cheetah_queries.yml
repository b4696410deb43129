# Evidence on the paper's mo-halfcheetah-v5 with the query settings zoo_configs/lemur.yml ships for it: LEMUR, the
# Oracle, Utilitarian and LEMUR with the ensemble reward model, 3 seeds each, at the budget of
# experiments/evidence_cheetah.yml (8k pre-training + 60k MORL env steps, 6 members, turns of 5000 steps, 1200 labels
# per teacher, H = 50). Results: docs/results.md, files under docs/evidence/mo-halfcheetah-v5/runs/.
#
#   python -m sb3_lemur.experiment experiments/evidence_cheetah_queries.yml --max-procs 1     # resumes; skips finished runs
#   python -m sb3_lemur.report logs/evidence_cheetah_queries -o docs/evidence/mo-halfcheetah-v5/report.md
#
# Queries (the zoo block's defaults for this env, not the paper's: docs/deviations.md): half of each session's segments
# from the 10k most recent transitions (query_source: mixture), the pairs the model disagrees on most from a pool of
# 10 x M (query_sampler: disagreement). The schedule scales the paper's evenly spaced sessions to this budget: 5
# sessions of M = 240 at MORL steps 0, 10k, 25k, 40k and 50k, so that the last ones come after the members run.
# Every method gets the same budget; the Oracle asks no queries, so the query keys change nothing for it. The runs
# used MORL/D's sequential turns, the zoo block's engine for this env, and each names it.
log_dir: logs/evidence_cheetah_queries
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
                     "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
                     "population.engine:sequential"]
  - {name: oracle, algo: oracle, env: mo-halfcheetah-v5, params: *budget}
  - {name: utilitarian, algo: utilitarian, env: mo-halfcheetah-v5, params: *budget}
  - name: lemur_ensemble
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000", "reward_model.kind:ensemble",
             "population.engine:sequential"]

# LEMUR on mo-halfcheetah-v5 with each population engine, seeds 3 to 6: more seeds for the comparison of
# experiments/evidence_cheetah_queries.yml (the sequential engine, seeds 0-2) with experiments/evidence_cheetah_shipped.yml
# (the batched engine with its first iteration solo, seeds 0-2). Same budget and query settings as both: 8k pre-training
# + 60k MORL env steps, 6 members, turns of 5000 env steps, 1200 labels per teacher in 5 sessions of M = 240 at MORL
# steps 0, 10k, 25k, 40k and 50k; only the engine differs. Results: docs/results.md, files under
# docs/evidence/engine/mo-halfcheetah-v5/runs/<name>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/engine_lemur_cheetah.yml --max-procs 2     # resumes; skips finished runs
log_dir: logs/engine_lemur_cheetah
seeds: [3, 4, 5, 6]
threads_per_run: 1
runs:
  - name: lemur_sequential
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:sequential"]
  - name: lemur_batched_warmup
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:6",
             "population.warmup_engine:batched"]

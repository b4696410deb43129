# experiments/engine_seqwarmup_cheetah.yml with three sequential warm-up turns instead of six
# (population.warmup_turns: 3): members 0 to 2 each take one solo turn of the sequential engine, then all six act at
# once. Against morl-baselines' MORL/D on the Oracle this reaches the peer's front sooner
# (bench/sample_efficiency.py, ours:default@batched-seqwarmup3); this file asks whether LEMUR keeps the sequential
# engine's policy set with it. Same budget, query settings and seeds as engine_seqwarmup_cheetah.yml; the first 15k
# MORL env steps are its runs' own. Files under docs/evidence/engine/mo-halfcheetah-v5/runs/<name>_s<seed>/. On 7 seeds
# LEMUR's policy set is at 0.94x the sequential engine's (six turns: 0.975x), the Oracle's at 0.995x six turns'
# (docs/results.md, "LEMUR on the batched engine").
#
#   python -m sb3_lemur.experiment experiments/engine_seqwarmup3_cheetah.yml --max-procs 2     # resumes; skips finished runs
log_dir: logs/engine_seqwarmup3_cheetah
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur_batched_seqwarmup3
    seeds: [0, 1, 2, 3, 4, 5, 6]
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:3", "population.warmup_engine:sequential"]
  - name: batched_seqwarmup3
    algo: oracle
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:3", "population.warmup_engine:sequential"]

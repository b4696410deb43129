# The batched engine on mo-halfcheetah-v5 with its first iteration run as the sequential engine's turns
# (population.warmup_turns: 6, population.warmup_engine: sequential): one env, reset for each member, so with the same
# seed the first 30k MORL env steps are the sequential runs' own, step for step; then the buffer is regrouped into
# one column per member and all six act at once for the second 30k. LEMUR against experiments/evidence_cheetah_queries.yml's
# lemur (the sequential engine) and experiments/engine_lemur_cheetah.yml's lemur_batched_warmup (the batched warm-up:
# the turn's member in six env copies); the Oracle against evidence_cheetah_queries.yml's oracle and
# experiments/engine_cheetah.yml's batched_warmup. Same budget and query settings as those: 8k pre-training + 60k MORL
# env steps, 6 members, turns of 5000 env steps; LEMUR asks 1200 labels per teacher in 5 sessions of M = 240 at MORL
# steps 0, 10k, 25k, 40k and 50k (the Oracle asks none). LEMUR runs seeds 0 to 6 (the sequential engine's seeds 3 to 6
# are experiments/engine_lemur_cheetah.yml's lemur_sequential), the Oracle 0 to 2. Results: docs/results.md, files under
# docs/evidence/engine/mo-halfcheetah-v5/runs/<name>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/engine_seqwarmup_cheetah.yml --max-procs 2     # resumes; skips finished runs
log_dir: logs/engine_seqwarmup_cheetah
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur_batched_seqwarmup
    seeds: [0, 1, 2, 3, 4, 5, 6]
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:6", "population.warmup_engine:sequential"]
  - name: batched_seqwarmup
    algo: oracle
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:6", "population.warmup_engine:sequential"]

# The batched population engine against the sequential one with the Oracle on MO-HalfCheetah, at the evidence budget
# of experiments/evidence_cheetah_queries.yml (8k pre-training + 60k MORL env steps, 6 members, turns of 5000 env
# steps; its query keys change nothing for the Oracle, which asks none). The sequential side is that file's Oracle
# runs (docs/evidence/mo-halfcheetah-v5/runs/oracle_s<seed>/); only population.engine and population.warmup_turns
# differ here. Both keys are named in every run.
#
#   python -m sb3_lemur.experiment experiments/engine_cheetah.yml --max-procs 1
#
# batched_warmup: the first iteration (6 solo turns, MORL/D's transfer of trained actors to untrained neighbours) as
# the sequential engine, then all members at once; batched: all members at once from the start.
log_dir: logs/engine_cheetah
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: batched_warmup
    algo: oracle
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "checkpoint_freq:5000",
                     "population.engine:batched", "population.warmup_turns:6",
                     "population.warmup_engine:batched"]
  - name: batched
    algo: oracle
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "checkpoint_freq:5000", "population.engine:batched",
             "population.warmup_turns:0"]

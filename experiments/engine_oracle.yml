# The two population engines with the Oracle on MO-HalfCheetah: does the batched engine (all members act
# at once, one fused update) reach the sequential engine's (the paper's MORL/D turns) hypervolume at equal env steps?
#
#   python -m sb3_lemur.experiment experiments/engine_oracle.yml --max-procs 1
#   python -m sb3_lemur.report logs/engine_oracle -o docs/engine_oracle/report.md
#
# Budget: 2k pre-training + 30k MORL env steps (over all members), 6 members, turns of 5000 env steps, the zoo's
# MO-HalfCheetah member (critic and entropy lr 1e-3, MO-SAC's init, batch 256), 5 evaluation episodes per member,
# 2 seeds, 1 torch thread per run. Only population.engine differs.
log_dir: logs/engine_oracle
seeds: [0, 1]
threads_per_run: 1
runs:
  - name: sequential
    algo: oracle
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:2000", "explorer.learning_starts:500", "n_timesteps:30000",
                     "population.exchange_every:5000", "checkpoint_freq:10000", "population.engine:sequential"]
  - name: batched
    algo: oracle
    env: mo-halfcheetah-v5
    params: ["explorer_steps:2000", "explorer.learning_starts:500", "n_timesteps:30000",
             "population.exchange_every:5000", "checkpoint_freq:10000", "population.engine:batched",
             "population.warmup_turns:0"]

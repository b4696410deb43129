# LEMUR on mo-halfcheetah-v5 with the batched engine's code path and every turn solo (population.warmup_turns: 12, all
# twelve turns of the 60k-step MORL stage): the runs of experiments/engine_lemur_cheetah.yml's lemur_batched_warmup
# (and experiments/evidence_cheetah_shipped.yml) with only the turns after the first iteration changed. Until 30k MORL
# steps the two are the same solo turns; after it, these give one member a whole turn of 5000 env steps, as the
# sequential engine does, where lemur_batched_warmup has all six members act at once. Seeds 0, 2 and 4 are the three
# whose lemur_batched_warmup members did not run by 30k (best teacher-A return -85, -3 and -51) and ended at 1.4e6 to
# 1.5e6; seed 1 is one whose members did run by then (336; it ended at 3.74e6). Results: docs/results.md, files
# under docs/evidence/engine/mo-halfcheetah-v5/runs/lemur_batched_solo_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/engine_lemur_solo.yml --max-procs 2     # resumes; skips finished runs
log_dir: logs/engine_lemur_solo
seeds: [0, 1, 2, 4]
threads_per_run: 1
runs:
  - name: lemur_batched_solo
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:12",
             "population.warmup_engine:batched"]

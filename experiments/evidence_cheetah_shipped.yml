# LEMUR on mo-halfcheetah-v5 with the query settings zoo_configs/lemur.yml ships for this env and the batched population
# engine with its first iteration solo in the six env copies (population.warmup_turns: 6, population.warmup_engine:
# batched; the zoo block's engine when these ran), at the budget of experiments/evidence_cheetah_queries.yml
# (8k pre-training + 60k MORL env steps, 6 members, turns of 5000 env steps, 1200 labels per teacher in 5 sessions of
# M = 240 at MORL steps 0, 10k, 25k, 40k and 50k). That file's runs pin MORL/D's sequential turns; only the engine
# differs here. Results: docs/results.md, files under docs/evidence/engine/mo-halfcheetah-v5/runs/lemur_<engine>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/evidence_cheetah_shipped.yml --max-procs 1     # resumes; skips finished runs
log_dir: logs/evidence_cheetah_shipped
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
             "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
             "population.engine:batched", "population.warmup_turns:6",
             "population.warmup_engine:batched"]

# The baselines of experiments/cheetah_members3_cadence.yml at its settings, for an equal comparison with LEMUR there:
# Utilitarian (one SAC on the mean of the per-teacher learned rewards) and LEMUR with the ensemble reward model (the
# paper's main ablation, 3 members), both with one session of M = 100 after every turn (12 sessions at MORL steps
# 0, 5k, ..., 55k, 1200 labels per teacher), 8k pre-training + 60k MORL env steps, the zoo block's query settings, the
# sequential engine. The Oracle asks no queries: its 3-member runs are those of experiments/evidence_cheetah_members3.yml.
# Results: docs/results.md, files under docs/evidence/mo-halfcheetah-v5/members3/levers/runs/<name>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/cheetah_cadence_baselines.yml --max-procs 1   # resumes; skips finished runs
log_dir: logs/cheetah_cadence_baselines
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: utilitarian_every_turn
    algo: utilitarian
    env: mo-halfcheetah-v5
    params: &cadence ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                      "population.exchange_every:5000", "queries_per_session:100", "total_queries:1200",
                      "feedback_steps:null", "feedback_interval:5000", "checkpoint_freq:5000",
                      "population.engine:sequential"]
  - name: lemur_ensemble_every_turn
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:100", "total_queries:1200",
             "feedback_steps:null", "feedback_interval:5000", "checkpoint_freq:5000",
             "population.engine:sequential", "population.pop_size:3", "reward_model.kind:ensemble"]

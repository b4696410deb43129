# Evidence on the paper's mo-halfcheetah-v5: LEMUR, the Oracle, Utilitarian and LEMUR with the ensemble reward model
# (the paper's main ablation), the paper's teachers (zoo_configs/lemur.yml), 3 seeds each, at the largest budget that
# fits this machine across sessions, with the paper's uniform queries and MORL/D's sequential turns. Superseded by
# experiments/evidence_cheetah_queries.yml (the shipped query settings); its tables and run files were under
# docs/results_cheetah/ and are in git history (git show f00f328:docs/results_cheetah/report.md).
#
#   python -m sb3_lemur.experiment experiments/evidence_cheetah.yml --max-procs 1     # resumes; skips finished runs
#   python -m sb3_lemur.report logs/evidence_cheetah -o logs/evidence_cheetah/report.md
#
# Budget (the paper's in brackets): 8k pre-training env steps [1e5], 60k MORL env steps over all members [7.5e5: 8 %],
# 6 members, turns of 5000 env steps [10 000], M = 300 queries per teacher and session [300], 4 sessions at MORL
# steps 0, 15k, 30k, 45k (K = 15 000 [60 000]: four times the paper's sessions per step, so that LEMUR learns from
# more than one session at this budget), 1200 labels per teacher [3900], H = 50, reward-model epochs 100 / 30.
# Members: the zoo's default member (critic and entropy lr 1e-3, MO-SAC's init, batch 256 [1024], SB3's auto entropy
# target; measured in bench/sample_efficiency.py). Reference point: the rule of sb3_lemur/metrics/reference.py.
log_dir: logs/evidence_cheetah
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-halfcheetah-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:300", "total_queries:1200",
                     "feedback_interval:15000", "checkpoint_freq:5000",
                     "query_sampler:uniform", "query_source:uniform", "population.engine:sequential"]
  - {name: oracle, algo: oracle, env: mo-halfcheetah-v5, params: *budget}
  - {name: utilitarian, algo: utilitarian, env: mo-halfcheetah-v5, params: *budget}
  - name: lemur_ensemble
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:300", "total_queries:1200",
             "feedback_interval:15000", "checkpoint_freq:5000", "reward_model.kind:ensemble",
             "query_sampler:uniform", "query_source:uniform", "population.engine:sequential"]

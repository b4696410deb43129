# Paper ablation 'query_budget' on MO-Cheetah (mo-halfcheetah-v5; teachers A=[0.6, 0.4], B=[0.4, 0.6] unless a run
# overrides them).
# Query-budget ablation: total_queries per teacher in {260, 1300, 2600, 3900, 5200} (3900 is the zoo default, Figure 3);
# every arm keeps the default schedule (first session after pre-training, then every K = 60000 MORL steps: 13
# sessions) and spreads its budget evenly over it, queries_per_session = total_queries / 13 (20, 100, 200, 300, 400).
# tests/test_experiment_files.py checks that each arm spends exactly its budget (sb3_lemur/preferences/schedule.py).
#
# Paper budget: every run uses zoo_configs/lemur.yml's mo-halfcheetah-v5 block (7.5e5 MORL steps, 1e5
# pre-training steps, 3900 queries per teacher: 13 sessions of 300, K = 60000) and changes only the keys in its params; 5 seeds (0-4).
#
#   python -m sb3_lemur.experiment experiments/ablation_query_budget.yml --max-procs 5
#   python -m sb3_lemur.report logs/ablation_query_budget
#
# Small budget (a smoke test, minutes per run, not the paper's numbers): the runner has no command-line
# overrides (-f only moves the log folder), so budgets live in each run's params. Either run
#
#   python -m sb3_lemur.experiment experiments/ablations_small.yml
#
# which holds every ablation at a small budget with 1 seed, or copy this file, set `seeds: [0]` and a new
# log_dir, and prepend to every run's params (later overrides win, so keep the ablation's own keys last):
#
#   "n_timesteps:20000", "explorer_steps:5000", "population.exchange_every:2500", "feedback_interval:5000",
#   "total_queries:900", "member.batch_size:256", "checkpoint_freq:5000"
#
# Values tied to the budget (query totals, join and change steps) need scaling too; ablations_small.yml does.
#
# -f LOG_DIR sends the runs elsewhere; invoking the runner again skips finished runs and resumes killed ones.
log_dir: logs/ablation_query_budget
seeds: [0, 1, 2, 3, 4]
threads_per_run: 1
runs:
  - {name: queries_260, algo: lemur, env: mo-halfcheetah-v5, params: ["total_queries:260", "queries_per_session:20"]}
  - {name: queries_1300, algo: lemur, env: mo-halfcheetah-v5, params: ["total_queries:1300", "queries_per_session:100"]}
  - {name: queries_2600, algo: lemur, env: mo-halfcheetah-v5, params: ["total_queries:2600", "queries_per_session:200"]}
  - {name: queries_3900, algo: lemur, env: mo-halfcheetah-v5, params: ["total_queries:3900", "queries_per_session:300"]}
  - {name: queries_5200, algo: lemur, env: mo-halfcheetah-v5, params: ["total_queries:5200", "queries_per_session:400"]}

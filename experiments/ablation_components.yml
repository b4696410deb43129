# Paper ablation 'components' on MO-Cheetah (mo-halfcheetah-v5; teachers A=[0.6, 0.4], B=[0.4, 0.6] unless a run
# overrides them).
# Component ablation: LEMUR against LEMUR without its shared replay buffer, without relabelling the buffer with the
# current reward models, and without k-NN state-entropy pre-training (explorer_steps:0).
#
# Paper budget: every run uses zoo_configs/lemur.yml's mo-halfcheetah-v5 block (7.5e5 MORL steps, 1e5
# pre-training steps, 3900 queries per teacher: 13 sessions of 300, K = 60000) and changes only the keys in its params; 5 seeds (0-4).
# Without a shared buffer each member keeps its own, which only the sequential engine does, so that run names it; the
# others take the block's engine (batched after the sequential engine's own first iteration, as much per env step on
# this env: docs/results.md).
#
#   python -m sb3_lemur.experiment experiments/ablation_components.yml --max-procs 5
#   python -m sb3_lemur.report logs/ablation_components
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
log_dir: logs/ablation_components
seeds: [0, 1, 2, 3, 4]
threads_per_run: 1
runs:
  - {name: lemur, algo: lemur, env: mo-halfcheetah-v5, params: []}
  - {name: no_shared_buffer, algo: lemur, env: mo-halfcheetah-v5, params: ["population.shared_buffer:false", "population.engine:sequential"]}
  - {name: no_relabel, algo: lemur, env: mo-halfcheetah-v5, params: ["population.relabel:false"]}
  - {name: no_pretraining, algo: lemur, env: mo-halfcheetah-v5, params: ["explorer_steps:0"]}

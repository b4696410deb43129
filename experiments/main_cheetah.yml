# The paper's main comparison on MO-HalfCheetah (teachers A = [0.6, 0.4], B = [0.4, 0.6] over forward velocity and
# control cost) at a budget that fits on 2 CPU cores: 2000 pre-training steps and 10 000 MORL steps (1.3 % of the
# paper's 7.5e5), 300 queries per teacher in two sessions (0 and 5000 steps; PbMORL half of it, its table's split),
# SAC batch 256 (the paper's 1024), member turns of 1000 steps. MORAL's experts and AIRL generators get 10 000 steps
# each and 2 demonstration episodes (the paper: 1e6, 2e5 and 50). At this budget no method learns to run: read the
# tables as a check that every method runs end to end on MuJoCo under one protocol, not as the paper's result.
#
#   python -m sb3_lemur.experiment experiments/main_cheetah.yml --max-procs 2
#   python -m sb3_lemur.report logs/main_cheetah -o logs/main_cheetah/report.md
log_dir: logs/main_cheetah
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-halfcheetah-v5
    params: &budget ["n_timesteps:10000", "explorer_steps:2000", "explorer.learning_starts:500", "queries_per_session:150",
                     "total_queries:300", "feedback_interval:5000", "population.exchange_every:1000", "member.batch_size:256",
                     "checkpoint_freq:5000"]
  - {name: oracle, algo: oracle, env: mo-halfcheetah-v5, params: *budget}
  - {name: utilitarian, algo: utilitarian, env: mo-halfcheetah-v5, params: *budget}
  - {name: naive, algo: naive, env: mo-halfcheetah-v5, params: *budget}
  - name: pbmorl_naive
    algo: pbmorl_naive
    env: mo-halfcheetah-v5
    params: &pbmorl_budget ["n_timesteps:10000", "explorer_steps:2000", "explorer.learning_starts:500", "queries_per_session:75",
                            "total_queries:150", "feedback_interval:5000", "population.exchange_every:1000",
                            "member.batch_size:256", "checkpoint_freq:5000"]
  - {name: pbmorl_utilitarian, algo: pbmorl_utilitarian, env: mo-halfcheetah-v5, params: *pbmorl_budget}
  - {name: fpbrl, algo: fpbrl, env: mo-halfcheetah-v5, params: *budget}
  - name: moral
    algo: moral
    env: mo-halfcheetah-v5
    params: ["n_timesteps:10000", "explorer_steps:2000", "explorer.learning_starts:500", "population.exchange_every:1000",
             "member.batch_size:256", "checkpoint_freq:5000", "moral.expert_steps:10000", "moral.expert_learning_starts:1000",
             "moral.expert_batch_size:256", "moral.demo_episodes:2", "moral.airl_generator_steps:10000",
             "moral.airl_generator_learning_starts:1000",
             "moral.active_queries:600", "moral.query_interval:16"]

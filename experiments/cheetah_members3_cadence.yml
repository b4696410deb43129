# LEMUR on mo-halfcheetah-v5 with 3 members and the paper's session cadence scaled to this budget: one session every
# turn (K = 5000 MORL steps), 12 sessions of M = 100 at MORL steps 0, 5k, ..., 55k, for the same 1200 labels per teacher
# as experiments/evidence_cheetah_members3.yml (5 sessions of M = 240 at 0, 10k, 25k, 40k and 50k), from which it
# differs in the schedule only: 8k pre-training + 60k MORL env steps, turns of 5000 steps, H = 50, the zoo block's
# query settings (disagreement over a pool drawn half from the 10k most recent transitions), the sequential engine.
# The paper asks 13 sessions over 7.5e5 steps, one every 60k; each session here follows a member's turn, so half of
# its segments come from the policy that just trained. Utilitarian at the same schedule is in
# experiments/cheetah_cadence_baselines.yml. Results: docs/results.md, files under
# docs/evidence/mo-halfcheetah-v5/members3/levers/runs/<name>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/cheetah_members3_cadence.yml --max-procs 2   # resumes; skips finished runs
log_dir: logs/cheetah_members3_cadence
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur_every_turn
    algo: lemur
    env: mo-halfcheetah-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:100", "total_queries:1200",
             "feedback_steps:null", "feedback_interval:5000", "checkpoint_freq:5000",
             "population.engine:sequential", "population.pop_size:3"]

# MO-Hopper evidence with the policy set as the run's front: the Oracle and LEMUR, 3 seeds each, at the budget of
# experiments/evidence_hopper.yml (8k pre-training + 60k MORL env steps, 6 members, turns of 5000 steps; LEMUR asks
# 4 sessions of M = 300 queries per teacher at MORL steps 0, 15k, 30k, 45k: 1200 labels per teacher), with the
# members of zoo_configs/lemur.yml's MO-Hopper block as it ships (batch 1024, critic learning rate 1e-4, target
# entropy scale 0.3): of the levers of experiments/hopper_forgetting.yml, the one whose final members kept what the
# population found (docs/results.md, MO-Hopper). Every results.json holds both fronts: the policy set (the
# re-played archive) and the final members. Results: docs/results.md and docs/evidence/mo-hopper-v5/.
#
#   python -m sb3_lemur.experiment experiments/evidence_hopper_policy_set.yml --max-procs 2   # resumes; skips finished runs
#   python -m sb3_lemur.report docs/evidence/mo-hopper-v5/runs -o docs/evidence/mo-hopper-v5/report.md
#
# One run takes about an hour of one core (the Oracle's seed 0: 3629 s), 2.5x the default member's batch of 256.
log_dir: logs/evidence_hopper_policy_set
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  # The Oracle has no queries, so its parameters are the budget alone (its seed 0 is hopper_forgetting.yml's
  # zoo_member run: the same command).
  - name: oracle
    algo: oracle
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "checkpoint_freq:5000"]
  - name: lemur
    algo: lemur
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "checkpoint_freq:5000", "queries_per_session:300",
             "total_queries:1200", "feedback_interval:15000"]

# MO-Hopper evidence with the policy set as the run's front: the Oracle and LEMUR, 3 seeds each, at the budget of
# experiments/evidence_hopper.yml (8k pre-training + 60k MORL env steps, 6 members, turns of 5000 steps,
# 4 sessions of M = 300 queries per teacher at MORL steps 0, 15k, 30k, 45k: 1200 labels per teacher), with the
# critic and entropy-coefficient learning rate at 3e-4 instead of 1e-3: the largest lever of
# experiments/hopper_forgetting.yml (the Oracle's seeds 0 and 1). Every results.json holds both fronts: the policy
# set (re-played archive) and the final members. Results: docs/results.md (MO-Hopper) and docs/evidence/mo-hopper-v5/.
#
#   python -m sb3_lemur.experiment experiments/evidence_hopper_policy_set.yml --max-procs 2   # resumes; skips finished runs
#   python -m sb3_lemur.report docs/evidence/mo-hopper-v5/runs -o docs/evidence/mo-hopper-v5/report.md
log_dir: logs/evidence_hopper_policy_set
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: oracle
    algo: oracle
    env: mo-hopper-v5
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:300", "total_queries:1200",
                     "feedback_interval:15000", "checkpoint_freq:5000", "member.batch_size:256",
                     "member.critic_learning_rate:0.0003", "member.ent_coef_learning_rate:0.0003",
                     "member.network_init:mo_sac", "member.target_entropy_scale:null"]
  - {name: lemur, algo: lemur, env: mo-hopper-v5, params: *budget}

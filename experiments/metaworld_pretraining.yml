# MO-MetaWorld Drawer-Close: LEMUR and the Oracle with 30k pre-training steps instead of the 8k of
# experiments/evidence_metaworld.yml (the paper pre-trains for 1e5), everything else as there: 60k MORL env steps,
# 6 members, turns of 5000 steps, 4 sessions of M = 300 uniform queries per teacher at MORL steps 0, 15k, 30k and 45k,
# the MuJoCo evidence member. Results: docs/results.md, files under
# docs/evidence/mo-metaworld-drawer-close-v3/levers/runs/<name>_s<seed>/.
#
#   MUJOCO_GL=osmesa python -m sb3_lemur.experiment experiments/metaworld_pretraining.yml --max-procs 2   # resumes
log_dir: logs/metaworld_pretraining
seeds: [0, 1]
threads_per_run: 1
runs:
  - name: lemur_pre30k
    algo: lemur
    env: mo-metaworld-drawer-close-v3
    params: &budget ["explorer_steps:30000", "explorer.learning_starts:1000", "n_timesteps:60000",
             "population.exchange_every:5000", "queries_per_session:300", "total_queries:1200",
             "feedback_interval:15000", "checkpoint_freq:5000", "member.batch_size:256",
             "member.critic_learning_rate:0.001", "member.ent_coef_learning_rate:0.001",
             "member.network_init:mo_sac", "member.target_entropy_scale:null"]
  - {name: oracle_pre30k, algo: oracle, env: mo-metaworld-drawer-close-v3, params: *budget}

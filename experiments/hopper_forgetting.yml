# Why MO-Hopper members lose what they learned: one change at a time on the Oracle (the reward is not in question),
# seed 0, against the evidence budget of experiments/evidence_hopper.yml (8k pre-training + 60k MORL env steps,
# 6 members, turns of 5000 steps, update_passes 10, the zoo's default member: critic lr 1e-3, batch 256).
# The unchanged baseline is the committed Oracle seed 0 of that file (same commit of the core, same seed).
#
#   python -m sb3_lemur.experiment experiments/hopper_forgetting.yml --max-procs 1
#
# Results of passes0 and critic3e-4 (run at commit 910dcbf), turn10k and zoo_member (commit 21b1814):
# docs/evidence/mo-hopper-v5/forgetting/runs/ and docs/results.md (MO-Hopper). psa_off has not been run.
log_dir: logs/hopper_forgetting
seeds: [0]
threads_per_run: 1
runs:
  - name: passes0
    algo: oracle
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000", "population.exchange_every:5000", "checkpoint_freq:5000", "member.batch_size:256", "member.critic_learning_rate:0.001", "member.ent_coef_learning_rate:0.001", "member.network_init:mo_sac", "member.target_entropy_scale:null", "population.update_passes:0"]
  - name: critic3e-4
    algo: oracle
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000", "population.exchange_every:5000", "checkpoint_freq:5000", "member.batch_size:256", "member.critic_learning_rate:0.0003", "member.ent_coef_learning_rate:0.0003", "member.network_init:mo_sac", "member.target_entropy_scale:null"]
  - name: zoo_member
    algo: oracle
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000", "population.exchange_every:5000", "checkpoint_freq:5000"]
  - name: psa_off
    algo: oracle
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000", "population.exchange_every:5000", "checkpoint_freq:5000", "member.batch_size:256", "member.critic_learning_rate:0.001", "member.ent_coef_learning_rate:0.001", "member.network_init:mo_sac", "member.target_entropy_scale:null", "population.weight_adaptation:null"]
  - name: turn10k
    algo: oracle
    env: mo-hopper-v5
    params: ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000", "population.exchange_every:10000", "checkpoint_freq:5000", "member.batch_size:256", "member.critic_learning_rate:0.001", "member.ent_coef_learning_rate:0.001", "member.network_init:mo_sac", "member.target_entropy_scale:null"]

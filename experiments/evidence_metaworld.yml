# Evidence on the paper's MO-MetaWorld Drawer-Close (mo-metaworld-drawer-close-v3): LEMUR and the Oracle, 2 seeds
# each, at the CPU budget of the other MuJoCo evidence (experiments/evidence_hopper.yml, evidence_cheetah.yml), the
# paper's teachers ([0.6, 0.4]; [0.4, 0.6]) and reward-model settings (zoo_configs/lemur.yml). Results: docs/results.md ("MO-MetaWorld Drawer-Close").
#
#   MUJOCO_GL=osmesa python -m sb3_lemur.experiment experiments/evidence_metaworld.yml --max-procs 1   # resumes
#   python -m sb3_lemur.report logs/evidence_metaworld -o docs/evidence/mo-metaworld-drawer-close-v3/report.md
#
# Budget (the paper's in brackets): 8k pre-training env steps [1e5], 60k MORL env steps over all members [5e5: 12 %],
# 6 members, turns of 5000 env steps [10 000], M = 300 queries per teacher and session [300], 4 sessions at MORL
# steps 0, 15k, 30k, 45k (K = 15 000 [40 000]), 1200 labels per teacher [3900], H = 50, reward-model lr 1.5e-4,
# epochs 100 / 30; 5 evaluation episodes per member (each draws one of the task's 50 drawer positions; horizon 500).
# Members: the zoo's default member (critic and entropy lr 1e-3, MO-SAC's init, batch 256, SB3's auto entropy
# target), as on MO-Hopper, in place of the zoo's MetaWorld row (the paper's lr 1e-4 / Q lr 1e-4, batch 512), which
# learns slower at this budget on the MuJoCo tasks (bench/sample_efficiency.py).
# results.json's success_rate is Meta-World's info["success"] (the drawer closed at some step of the episode),
# averaged over the final members' evaluation episodes; policy_set_success_rate over the archive's re-play.
# Reference point [-100, -100] (zoo); MORL-Generalization has no Meta-World task, so there is no benchmark point.
# Time: 25 to 33 min per run, two runs at a time on the 2 CPU cores (docs/results.md).
log_dir: logs/evidence_metaworld
seeds: [0, 1]
threads_per_run: 1
runs:
  - name: lemur
    algo: lemur
    env: mo-metaworld-drawer-close-v3
    params: &budget ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:300", "total_queries:1200",
                     "feedback_interval:15000", "checkpoint_freq:5000", "member.batch_size:256",
                     "member.critic_learning_rate:0.001", "member.ent_coef_learning_rate:0.001",
                     "member.network_init:mo_sac", "member.target_entropy_scale:null"]
  - {name: oracle, algo: oracle, env: mo-metaworld-drawer-close-v3, params: *budget}

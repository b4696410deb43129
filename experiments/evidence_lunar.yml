# Evidence on the paper's mo-lunar-lander-v3 at the paper's full budget: zoo_configs/lemur.yml's block as it ships
# (discrete SAC members, lr 5e-5, batch 512, target entropy 0.3 x log|A|), 50k pre-training + 100k MORL env steps,
# 6 members, turns of 5000 steps, 13 feedback sessions of M = 200 queries per teacher at MORL steps 0, 5k, ..., 60k
# (2600 labels per teacher), H = 50, reward-model epochs 100 / 30, 5 evaluation episodes per member. LEMUR and the
# Oracle 3 seeds each, PbMORL (pbmorl_naive: one weight-conditioned model over pooled labels, Envelope Q-learning on
# discrete actions) and Utilitarian 2 seeds each. Results so far: docs/results.md, "MO-LunarLander at the paper's budget".
#
#   python -m sb3_lemur.experiment experiments/evidence_lunar.yml --max-procs 1     # resumes; skips finished runs
#   python -m sb3_lemur.report docs/evidence/mo-lunar-lander-v3/runs -o docs/evidence/mo-lunar-lander-v3/report.md
# (after copying each finished run's results.json, progress.csv and config.yml to
# docs/evidence/mo-lunar-lander-v3/runs/<name>_s<seed>/)
#
# Order: the runner goes entry by entry, seed by seed; LEMUR and the Oracle come first so that they finish first.
# Reference points: results.json scores the teacher utilities at the rule's ref_point [-190, -100] and the native
# returns at the MORL-Generalization benchmark's native_ref_point [-101, -1001, -101, -101] (both from the zoo);
# success_rate is the landing rate (docs/guide/environments.md).
# Checkpoints every 5000 env steps, in pre-training (50k steps) as in the MORL stage (each turn), so a stopped run
# resumes from its last checkpoint.
# Time, measured at this budget with one run per core: the Oracle 57 min, LEMUR 71 min (docs/results.md).
log_dir: logs/evidence_lunar
threads_per_run: 1
runs:
  - {name: lemur, algo: lemur, env: mo-lunar-lander-v3, params: &budget ["checkpoint_freq:5000"], seeds: [0, 1, 2]}
  - {name: oracle, algo: oracle, env: mo-lunar-lander-v3, params: *budget, seeds: [0, 1, 2]}
  - {name: pbmorl, algo: pbmorl_naive, env: mo-lunar-lander-v3, params: *budget, seeds: [0, 1]}
  - {name: utilitarian, algo: utilitarian, env: mo-lunar-lander-v3, params: *budget, seeds: [0, 1]}

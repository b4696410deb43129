# Is LEMUR above one SAC on the mean learned reward when the teachers really disagree? With the paper's anchors on
# mo-halfcheetah-v5 (A = [0.6, 0.4], B = [0.4, 0.6]) both teachers gain from running, so the front is almost one point
# and Utilitarian, whose one policy gets every env step, scores above even the Oracle's population. This file runs
# LEMUR, Utilitarian and the Oracle at the paper's "harder" conflict level (A = [0.9, 0.1], B = [0.1, 0.9],
# Appendix "Varying levels of teacher conflict"), where B's utility is highest standing still and A's running, with
# the settings of experiments/evidence_cheetah_members3.yml otherwise: 3 members, 8k pre-training + 60k MORL env steps,
# the zoo block's query settings, 1200 labels per teacher in 5 sessions of M = 240 at MORL steps 0, 10k, 25k, 40k and
# 50k, turns of 5000 steps, the sequential engine. The reference point follows the random-policy rule for these
# teachers (sb3_lemur.metrics.reference's random_policy_returns and reference_point with these weights, 20 episodes
# from seed 0: mean -266.7 / -1805.9, std 77.6 / 22.7).
# Results: docs/results.md, files under docs/evidence/mo-halfcheetah-v5/conflict/runs/<name>_s<seed>/.
#
#   python -m sb3_lemur.experiment experiments/cheetah_conflict.yml --max-procs 2   # resumes; skips finished runs
log_dir: logs/cheetah_conflict
seeds: [0, 1, 2]
threads_per_run: 1
runs:
  - name: lemur_harder
    algo: lemur
    env: mo-halfcheetah-v5
    params: &harder ["explorer_steps:8000", "explorer.learning_starts:1000", "n_timesteps:60000",
                     "population.exchange_every:5000", "queries_per_session:240", "total_queries:1200",
                     "feedback_steps:[0, 10000, 25000, 40000, 50000]", "checkpoint_freq:5000",
                     "population.engine:sequential", "population.pop_size:3",
                     "teachers:[{name: A, weights: [0.9, 0.1]}, {name: B, weights: [0.1, 0.9]}]",
                     "ref_point:[-430.0, -1860.0]"]
  - {name: utilitarian_harder, algo: utilitarian, env: mo-halfcheetah-v5, params: *harder}
  - {name: oracle_harder, algo: oracle, env: mo-halfcheetah-v5, params: *harder}

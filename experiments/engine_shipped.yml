# The two population engines with the Oracle on the shipped env, at its zoo budget (2k pre-training + 6k MORL env
# steps, 3 members, turns of 1000 env steps): does the batched engine (all members act at once, one fused update)
# reach the sequential engine's (the paper's MORL/D turns) hypervolume at equal env steps, and does a warm-up of solo
# turns (population.warmup_turns: the first iteration run one member at a time, as the sequential engine) close a gap?
#
#   python -m sb3_lemur.experiment experiments/engine_shipped.yml --max-procs 1
#   python -m sb3_lemur.report logs/engine_shipped -o docs/engine_shipped/report.md
#
# 5 seeds, 1 torch thread per run. Only the population keys named in each run differ.
log_dir: logs/engine_shipped
seeds: [0, 1, 2, 3, 4]
threads_per_run: 1
runs:
  - {name: sequential, algo: oracle, env: mo-two-goal-point-v0, params: ["population.engine:sequential"]}
  - {name: batched, algo: oracle, env: mo-two-goal-point-v0, params: ["population.engine:batched"]}
  - {name: batched_warmup, algo: oracle, env: mo-two-goal-point-v0,
     params: ["population.engine:batched", "population.warmup_turns:3"]}

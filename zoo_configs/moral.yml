# MORAL (the paper's Appendix F and its two MORAL tables): experts trained on each teacher's ground-truth utility,
# demonstrations, one AIRL discriminator per teacher trained against a live SAC generator, then one SAC on the frozen
# AIRL rewards scalarised by the mean of a Bradley-Terry weight posterior updated by volume-removal queries.
# The `moral` section's defaults are the paper's tables (sb3_lemur/baselines/settings.py); everything else is LEMUR's
# (base_config): explorer, teachers, H, env-step budget, SAC member settings (population of one).
# query_interval must be at most n_timesteps / active_queries, or the query budget is not spent.
base_config: lemur

# The paper's 5000 active queries at a 200-step interval need 1e6 MORL steps; these envs have fewer, so the interval is
# shortened until the 5000 queries fit (tests/test_experiment_files.py checks it for every env).
mo-halfcheetah-v5:
  moral: {active_queries: 5000, query_interval: 140}  # 7.5e5 / 140 = 5357 query slots

mo-hopper-v5:
  moral: {active_queries: 5000, query_interval: 140}

mo-metaworld-drawer-close-v3:
  moral: {active_queries: 5000, query_interval: 90}   # 5e5 / 90 = 5555 query slots

mo-lunar-lander-v3:
  moral: {active_queries: 500, query_interval: 200}   # 1e5 MORL steps here: the paper's interval, 500 queries fit

# The small envs: expert, demonstration and AIRL budgets that fit their 6000-step MORL stage (our choice).
mo-two-goal-point-v0: &small_moral
  moral: {expert_steps: 3000, expert_learning_starts: 200, expert_batch_size: 128, expert_learning_rate: !!float 1e-3,
          expert_buffer_size: 3000, expert_net_arch: [64, 64], demo_episodes: 10, airl_generator_steps: 3000,
          airl_generator_learning_starts: 200, airl_disc_update_interval: 256, airl_disc_epochs: 10, airl_disc_batch: 128,
          airl_learning_rate: !!float 1e-3, airl_generator_buffer: 3000, airl_generator_batch: 128,
          airl_generator_net_arch: [64, 64], active_queries: 300, query_interval: 20,
          sac_learning_rate: !!float 1e-3, sac_batch_size: 128}

mo-two-goal-point-discrete-v0: *small_moral

# PbMORL-utilitarian (the paper's Appendix F and its PbMORL table): LEMUR's settings (base_config) except the query budget,
# 300 queries per session in total split across the teachers (per-teacher figures below, for two teachers), and the
# policy optimiser: MORL/D over the native objectives on continuous actions, Envelope Q-learning on MO-LunarLander.
base_config: lemur
all_envs:
  queries_per_session: 150          # 300 per session, split across 2 teachers
  total_queries: 2600               # half of LEMUR's per-teacher budget, the same split

mo-lunar-lander-v3:
  queries_per_session: 100          # LEMUR's 200 on this env, split the same way
  total_queries: 1000
  envelope: {learning_rate: !!float 3e-4, batch_size: 256, learning_starts: 1000, target_update_interval: 500, n_weight_samples: 16, net_arch: [256, 256]}

mo-two-goal-point-v0:
  queries_per_session: 50           # LEMUR's 100 on this env, split the same way
  total_queries: 150

mo-two-goal-point-discrete-v0:
  queries_per_session: 50
  total_queries: 150
  envelope: {learning_rate: !!float 1e-3, batch_size: 128, learning_starts: 200, target_update_interval: 200, n_weight_samples: 8, homotopy_steps: 3000, exploration_fraction: 0.3, net_arch: [64, 64]}

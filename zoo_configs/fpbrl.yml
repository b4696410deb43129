# FPbRL (the paper's Appendix F and its FPbRL table): a K-dim welfare reward model learned from Generalized-Gini-welfare
# preferences (K = the teachers), optimised on the GGF scalarisation whose largest weight goes to the currently worst-off
# objective. SB3 PPO on continuous actions, SAC-discrete (LEMUR's member settings) on MO-LunarLander.
# Everything else is LEMUR's (base_config): explorer, teachers, H, query schedule and budget (each welfare query costs
# every teacher one judgement), reward-model capacity, env-step budget.
base_config: lemur
all_envs:
  ppo: {learning_rate: !!float 3e-4, n_steps: 2048, n_minibatches: 32, n_epochs: 10, clip_range: 0.2, gae_lambda: 0.95, net_arch: [256, 256]}
  fpbrl: {ggf_weights: null, return_decay: 0.9}

# The small env: shorter rollouts so that its 6000 MORL steps make 23 policy-update iterations (our choice).
mo-two-goal-point-v0:
  ppo: {learning_rate: !!float 1e-3, n_steps: 256, n_minibatches: 4, n_epochs: 10, clip_range: 0.2, gae_lambda: 0.95, net_arch: [64, 64]}

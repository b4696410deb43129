# The paper's member hyperparameters (Appendix E, "Multi-Objective Policy Optimization"), query sampling (Section 4)
# and MORL/D's sequential turns where zoo_configs/lemur.yml departs from them; everything else comes from
# zoo_configs/lemur.yml (merged deeply). Use it with any algo that starts from LEMUR's block (lemur, oracle, ...):
#
#   python -m sb3_lemur.train --algo lemur --env mo-halfcheetah-v5 -conf zoo_configs/paper/lemur.yml
#
# Hopper, LunarLander and MetaWorld already use the paper's values in zoo_configs/lemur.yml.
base_config: ../lemur

mo-halfcheetah-v5:
  query_sampler: uniform            # "We sample trajectory pairs uniformly at random from the buffer" (Section 4)
  query_source: uniform
  member: {learning_rate: !!float 3e-4, critic_learning_rate: !!float 3e-4, ent_coef_learning_rate: null, network_init: sb3,
           batch_size: 1024, gamma: 0.99, target_entropy_scale: 0.3, net_arch: [256, 256]}
  population: {engine: sequential}  # MORL/D's turns (Algorithm 1); the zoo block's batched engine after the first iteration

# Not a paper task: the shipped env's batched engine, back to MORL/D's sequential turns.
mo-two-goal-point-v0:
  population: {engine: sequential}

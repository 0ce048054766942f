# Deterministic grid, actor-critic: pre-trained vs scratch (Figure 4), reduced to finish on a 2-core machine.
name: fig4_actor_critic_lag8_reduced
description: "Deterministic grid, actor-critic: pre-trained vs scratch (Figure 4), every rollout eight weights versions behind (max_policy_lag 8)"
reduction: "four_rooms (104 cells) instead of the 167-cell paper map; 3 seeds instead of 5; 8 random goals instead of every cell; 1M pre-training and 400k fine-tuning steps instead of 16M each; all other settings are the paper's"
slip: 0.0
algorithm: actor_critic
map: four_rooms
seeds: [0, 1, 2]
goals: 8
goal_seed: 7
pretrain_steps: 1000000
finetune_steps: 400000
eval_every: 25000
eval_episodes: 5
# The readings docs/results.md's numbers were run with (not the paper's max and ba):
reward_normalisation: minmax
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}
# Bounded policy lag, in process: every rollout acts on the weights eight
# updates old (the worst max_policy_lag: 8 allows), corrected by the learner.
max_policy_lag: 8

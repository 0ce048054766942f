# Deterministic grid, actor-critic: pre-trained vs scratch (Figure 5), reduced to finish on a 2-core machine.
name: fig5_actor_critic_reduced
description: "Deterministic grid, actor-critic: pre-trained vs scratch (Figure 5)"
reduction: "four_rooms (104 cells) instead of the 835-cell paper map; 3 seeds instead of 5; 8 random goals instead of every cell; 1M pre-training and 400k fine-tuning steps instead of 16M each; all other settings are the paper's"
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
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

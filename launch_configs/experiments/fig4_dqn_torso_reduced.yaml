# Why the pre-trained torso of a Q-network fine-tunes worse than a random one (Figure 5, DQN): at the start of fine-tuning it has 3x the dead units of a fresh network and 25x its feature norm (start_q.csv). Each variant fixes one of the two, with a fresh output layer as in fig4_dqn_cause_reduced's best pre-trained variant.
name: fig4_dqn_torso_reduced
description: "DQN (Nature CNN on RGB, goal drawn per episode), every variant with a fresh output layer: the pre-trained torso as it is, with its dead units recycled, with its features scaled to a fresh network's norm, and scratch"
reduction: "four_rooms (104 cells, 13x13 px) instead of the 167-cell paper map; 3 seeds instead of 6; 200k pre-training and 300k fine-tuning steps instead of 1M / 1.25M; all other settings are the paper's"
slip: 0.0
algorithm: dqn
map: four_rooms
seeds: [0, 1, 2]
goals: all
pretrain_steps: 200000
finetune_steps: 300000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 1}
# The readings docs/results.md's numbers were run with (not the paper's max, ba and 10 gradient steps):
reward_normalisation: minmax
dqn: {gradient_steps: 1}
variants:
  - {name: fresh_head, pretrain: maximising, empowerment: discounted, fresh_head: true}
  - {name: recycled, pretrain: maximising, empowerment: discounted, fresh_head: true, recycle_dead: true}
  - {name: rescaled, pretrain: maximising, empowerment: discounted, fresh_head: true, rescale_features: true}
  - {name: scratch, pretrain: none}

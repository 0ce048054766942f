# Deterministic grid, DQN on RGB with the Nature CNN: pre-trained vs scratch (Figure 4), reduced to finish on a 2-core machine.
name: fig4_dqn_reduced
description: "Deterministic grid, DQN (Nature CNN on RGB, goal drawn per episode): pre-trained vs scratch (Figure 4)"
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
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

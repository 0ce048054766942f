# Why a pre-trained Q-network fine-tunes worse than scratch (Figure 5, DQN): the candidates, each as a variant of fig4_dqn_reduced's protocol.
name: fig4_dqn_cause_reduced
description: "DQN (Nature CNN on RGB, goal drawn per episode): what a fine-tuning run takes from pre-training. The whole Q-network (as in fig4_dqn_reduced), the torso with a fresh output layer, the whole network with exploration starting at 0.1 instead of 1.0, both, and scratch"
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
  - {name: fresh_head, pretrain: maximising, empowerment: discounted, fresh_head: true}
  - {name: eps_0.1, pretrain: maximising, empowerment: discounted, finetune_eps_start: 0.1}
  - {name: fresh_head_eps_0.1, pretrain: maximising, empowerment: discounted, fresh_head: true, finetune_eps_start: 0.1}
  - {name: scratch, pretrain: none}

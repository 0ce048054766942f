# Why capacity-achieving fine-tunes faster here (Figure 3 left): is it how far behaviour cloning moves the network? π* cloned at the RL learning rate 1e-4 instead of 1e-3 (~1 min on 2 cores).
name: fig3_cause_bc_lr_reduced
description: "REINFORCE: capacity-achieving cloned at the RL learning rate (1e-4 instead of 1e-3) vs capacity-maximising (Figure 3, cause)"
reduction: "four_rooms (104 cells) instead of the 167-cell paper map; 3 seeds instead of 5; 8 random goals instead of every cell; 1M pre-training and 400k fine-tuning steps instead of 16M each; all other settings are the paper's"
slip: 0.0
algorithm: reinforce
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
pi_star: split
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
bc: {lr: 0.0001}

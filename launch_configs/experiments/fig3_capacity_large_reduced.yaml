# REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left) on the large map with the paper's pre-training budget; reduced goals, seeds and fine-tuning steps (~7 min on 2 cores).
name: fig3_capacity_large_reduced
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left)"
reduction: "the 835-cell large map (the layout this project once took for the paper's); 3 seeds instead of 5; 8 random goals instead of every cell; 16M pre-training (the paper's) and 1M fine-tuning steps instead of 16M"
slip: 0.0
algorithm: reinforce
map: large
seeds: [0, 1, 2]
goals: 8
goal_seed: 7
pretrain_steps: 16000000
finetune_steps: 1000000
eval_every: 25000
eval_episodes: 5
# The readings docs/results.md's numbers were run with (not the paper's max and ba):
reward_normalisation: minmax
pi_star: split
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

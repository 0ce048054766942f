# REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left) on the large map at the paper's budget: 16M pre-training and 16M fine-tuning steps per goal, evaluation every 25,000 steps with 5 episodes; 5 seeds × 8 random goals instead of every cell (~2.5 h on 2 cores; shards merge).
name: fig3_capacity_large_paper_budget
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left), paper budget"
reduction: "the 835-cell large map (the layout this project once took for the paper's) at the paper's 16M pre-training and 16M fine-tuning steps per goal; 8 random goals instead of every cell"
slip: 0.0
algorithm: reinforce
map: large
seeds: [0, 1, 2, 3, 4]
goals: 8
goal_seed: 7
pretrain_steps: 16000000
finetune_steps: 16000000
eval_every: 25000
eval_episodes: 5
# The readings docs/results.md's numbers were run with (not the paper's max and ba):
reward_normalisation: minmax
pi_star: split
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

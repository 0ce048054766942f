# REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left) on the paper map
# at the paper's budget: 16M pre-training and 16M fine-tuning steps per goal, evaluation every
# 25,000 steps with 5 episodes; 5 seeds x 8 random goals instead of every goal. About 1.9G env
# steps (80-100 min on 2 cores); split it by seed (`--seeds 0`, ...) and join with
# `empower experiment merge`.
name: fig3_capacity_paper_budget
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left), the paper's budget per goal"
reduction: "5 seeds x 8 random goals (goal_seed 7) instead of every goal; everything else is the paper's"
map: paper
slip: 0.0
algorithm: reinforce
seeds: [0, 1, 2, 3, 4]
goals: 8
goal_seed: 7
pretrain_steps: 16000000
finetune_steps: 16000000
eval_every: 25000
eval_episodes: 5
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

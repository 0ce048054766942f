# REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right)
# on the paper map at the paper's budget: 16M pre-training and 16M fine-tuning steps per goal,
# evaluation every 25,000 steps with 5 episodes; 5 seeds x 8 random goals (goal_seed 7, the
# goals of fig3_capacity_paper_budget) instead of every goal. A fine-tuning run's seeds depend
# on (seed, goal) only, so `E5` and `scratch` are the same runs as fig3_capacity_paper_budget's
# `maximising-E5` and `scratch`. About 3.8G env steps (75 min alone on 2 cores); split it by
# seed or variant (`--seeds 0`, `--variants E1,E3`) and join with `empower experiment merge`.
name: fig3_horizons_paper_budget
description: "REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right), the paper's budget per goal"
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
  - {name: E1, pretrain: maximising, empowerment: 1}
  - {name: E3, pretrain: maximising, empowerment: 3}
  - {name: E5, pretrain: maximising, empowerment: 5}
  - {name: E32, pretrain: maximising, empowerment: 32}
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

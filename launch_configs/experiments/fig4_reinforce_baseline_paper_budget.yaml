# Deterministic grid, REINFORCE with baseline: pre-trained on E_lambda vs scratch (Figure 4) on the paper map at
# the paper's budget: 16M pre-training and 16M fine-tuning steps per goal, evaluation every
# 25,000 steps with 5 episodes; 5 seeds x 8 random goals (goal_seed 7, the goals of
# fig3_capacity_paper_budget) instead of every goal. About 1.3G env steps (45-50 min alone on 2 cores);
# split it by seed (`--seeds 0`, ...) and join with `empower experiment merge`.
name: fig4_reinforce_baseline_paper_budget
description: "Deterministic grid, REINFORCE with baseline: pre-trained vs scratch (Figure 4), the paper's budget per goal"
reduction: "5 seeds x 8 random goals (goal_seed 7) instead of every goal; everything else is the paper's"
map: paper
slip: 0.0
algorithm: reinforce_baseline
seeds: [0, 1, 2, 3, 4]
goals: 8
goal_seed: 7
pretrain_steps: 16000000
finetune_steps: 16000000
eval_every: 25000
eval_episodes: 5
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

# REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right) on the large map at the paper's budget: 16M pre-training and 16M fine-tuning steps per goal, evaluation every 25,000 steps with 5 episodes; 5 seeds × 8 random goals (the same goals as fig3_capacity_large_paper_budget) instead of every cell.
# About 45-60 min per variant on 2 cores: run variants separately with `--variants E32,discounted --out results/fig4_a` and join the folders with `empower experiment merge results/fig4_a results/fig4_b --out results/fig3_horizons_large_paper_budget` (or shard it on a cluster: slurm/submit.sh).
name: fig3_horizons_large_paper_budget
description: "REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right), paper budget"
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
variants:
  - {name: E1, pretrain: maximising, empowerment: 1}
  - {name: E3, pretrain: maximising, empowerment: 3}
  - {name: E5, pretrain: maximising, empowerment: 5}
  - {name: E32, pretrain: maximising, empowerment: 32}
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

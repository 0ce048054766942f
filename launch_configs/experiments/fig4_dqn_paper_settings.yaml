# Fig. 4's DQN claim at the paper's DQN settings (10 gradient steps every 4 env steps,
# E / max E rewards, BA's pi*, greedy evaluation: the defaults), six seeds as the paper.
# 10 gradient steps make DQN about 300 env-steps/s here, so the budget is cut to what
# 2 cores finish in a session; run seed by seed and merge:
#   empower experiment launch_configs/experiments/fig4_dqn_paper_settings.yaml --seeds 0
#   ...
#   empower experiment merge results/fig4_dqn_paper_settings-seeds-* --out results/fig4_dqn_paper_settings
name: fig4_dqn_paper_settings
description: "Deterministic grid, DQN (Nature CNN on RGB, goal drawn per episode, 10 gradient steps per update): pre-trained vs scratch (Figure 4)"
reduction: "four_rooms (104 cells, 13x13 px) instead of the 167-cell paper map; 100k pre-training and 150k fine-tuning steps instead of 1M / 1.25M; all other settings are the paper's"
slip: 0.0
algorithm: dqn
map: four_rooms
seeds: [0, 1, 2, 3, 4, 5]
goals: all
pretrain_steps: 100000
finetune_steps: 150000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 1}
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

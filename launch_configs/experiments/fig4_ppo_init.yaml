# Fig. 4's PPO claim at the paper's PPO settings (1024 steps per env between updates, 4 envs:
# 4,096 transitions a rollout; SB3's n_steps), with both initialisations the paper's PPO
# table names: the pre-trained policy only (its critic starts fresh), and policy and critic.
# Six seeds as the paper; run seed by seed (`--seeds 0` ... `--seeds 5`) and merged with
#   empower experiment merge results/fig4_ppo_init-seeds-* --out results/fig4_ppo_init
name: fig4_ppo_init
description: "Deterministic grid, PPO (Nature CNN on RGB, goal drawn per episode): pre-trained policy, pre-trained policy and critic, scratch (Figure 4)"
reduction: "four_rooms (104 cells, 13x13 px) instead of the 167-cell paper map; 250k pre-training and 400k fine-tuning steps instead of 1M / 1.25M; all other settings are the paper's"
slip: 0.0
algorithm: ppo
map: four_rooms
seeds: [0, 1, 2, 3, 4, 5]
goals: all
pretrain_steps: 250000
finetune_steps: 400000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 4}
variants:
  - {name: discounted-policy, pretrain: maximising, empowerment: discounted, load_critic: false}
  - {name: discounted-full, pretrain: maximising, empowerment: discounted, load_critic: true}
  - {name: scratch, pretrain: none}

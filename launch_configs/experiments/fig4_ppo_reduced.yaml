# Deterministic grid, PPO on RGB with the Nature CNN: pre-trained vs scratch (Figure 4), reduced to finish on a 2-core machine.
name: fig4_ppo_reduced
description: "Deterministic grid, PPO (Nature CNN on RGB, goal drawn per episode): pre-trained vs scratch (Figure 4)"
reduction: "four_rooms (104 cells, 13x13 px) instead of the 167-cell paper map; 3 seeds instead of 6; 250k pre-training and 400k fine-tuning steps instead of 1M / 1.25M; all other settings are the paper's"
slip: 0.0
algorithm: ppo
map: four_rooms
seeds: [0, 1, 2]
goals: all
pretrain_steps: 250000
finetune_steps: 400000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 4}
# The readings docs/results.md's numbers were run with (not the paper's max and 1024 steps per env):
reward_normalisation: minmax
ppo: {steps_per_update: 256}
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

# Deterministic grid, PPO on RGB with the Nature CNN: pre-trained vs scratch (Figure 4), paper scale.
name: fig4_ppo
description: "Deterministic grid, PPO (Nature CNN on RGB, goal drawn per episode): pre-trained vs scratch (Figure 4)"
slip: 0.0
algorithm: ppo
map: paper
seeds: [0, 1, 2, 3, 4, 5]
# The goal of each fine-tuning episode is drawn uniformly from every free cell.
goals: all
pretrain_steps: 1000000
finetune_steps: 1250000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 4}
ppo: {load_critic: true}
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: discounted-policy-only, pretrain: maximising, empowerment: discounted, load_critic: false}
  - {name: scratch, pretrain: none}

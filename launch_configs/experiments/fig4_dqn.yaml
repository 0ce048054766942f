# Deterministic grid, DQN on RGB with the Nature CNN: pre-trained vs scratch (Figure 4), paper scale.
name: fig4_dqn
description: "Deterministic grid, DQN (Nature CNN on RGB, goal drawn per episode): pre-trained vs scratch (Figure 4)"
slip: 0.0
algorithm: dqn
map: paper
seeds: [0, 1, 2, 3, 4, 5]
goals: all
pretrain_steps: 1000000
finetune_steps: 1250000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 1}
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

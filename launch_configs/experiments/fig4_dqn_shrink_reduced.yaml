# Is the collapsed rank of the pre-trained Q-network's torso (srank 26 of 512 against a fresh network's 257, start_q.csv of fig4_dqn_torso_reduced) why it fine-tunes worse than scratch? Shrink-and-perturb mixes the pre-trained weights with the job's fresh ones before fine-tuning, which restores the rank step by step (start_q.csv shows it): if the rank were the cause, the AUC would rise with it. fresh_head and scratch are fig4_dqn_torso_reduced's rows (same seeds and jobs, so the same numbers run for run).
name: fig4_dqn_shrink_reduced
description: "DQN (Nature CNN on RGB, goal drawn per episode), every pre-trained variant with a fresh output layer: the pre-trained torso as it is, shrunk towards the fresh network (keeping 80 %, 50 %, 20 % of the pre-trained weights), and scratch"
reduction: "four_rooms (104 cells, 13x13 px) instead of the 167-cell paper map; 3 seeds instead of 6; 200k pre-training and 300k fine-tuning steps instead of 1M / 1.25M; all other settings are the paper's"
slip: 0.0
algorithm: dqn
map: four_rooms
seeds: [0, 1, 2]
goals: all
pretrain_steps: 200000
finetune_steps: 300000
eval_every: 25000
eval_episodes: 25
env: {num_envs: 1}
# The readings docs/results.md's numbers were run with (not the paper's max, ba and 10 gradient steps):
reward_normalisation: minmax
dqn: {gradient_steps: 1}
variants:
  - {name: fresh_head, pretrain: maximising, empowerment: discounted, fresh_head: true}
  - {name: shrunk_0.8, pretrain: maximising, empowerment: discounted, fresh_head: true, shrink_perturb: 0.8}
  - {name: shrunk_0.5, pretrain: maximising, empowerment: discounted, fresh_head: true, shrink_perturb: 0.5}
  - {name: shrunk_0.2, pretrain: maximising, empowerment: discounted, fresh_head: true, shrink_perturb: 0.2}
  - {name: scratch, pretrain: none}

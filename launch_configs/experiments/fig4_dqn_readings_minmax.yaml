# Fig. 4's DQN claim with one reading changed against fig4_dqn_paper_settings.yaml:
# min-max normalisation of the pre-training reward (the paper's "normalized to the
# range [0,1]" read as min-max) instead of E / max E. Only the pre-trained variant:
# scratch has no pre-training, so its runs are fig4_dqn_paper_settings' (same seeds,
# same goals); pair them with
#   empower experiment compare results/fig4_dqn_paper_settings:scratch \
#       results/fig4_dqn_readings_minmax:discounted
# Run seed by seed and merge, as fig4_dqn_paper_settings.
name: fig4_dqn_readings_minmax
description: "Deterministic grid, DQN (Nature CNN on RGB, goal drawn per episode, 10 gradient steps per update): pre-trained on min-max normalised E_lambda (Figure 4, one reading changed)"
reduction: "four_rooms (104 cells, 13x13 px) instead of the 167-cell paper map; 100k pre-training and 150k fine-tuning steps instead of 1M / 1.25M"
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
reward_normalisation: minmax
variants:
  - {name: discounted, pretrain: maximising, empowerment: discounted}

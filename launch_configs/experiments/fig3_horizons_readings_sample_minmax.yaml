# Fig. 3 right under the two readings that flip Fig. 3 left's verdict together: evaluation
# samples the policy and the pre-training reward is min-max normalised
# (fig3_capacity_1m_sample_minmax.yaml). 5 seeds x the 24 goals (goal_seed 7) of the other
# readings' runs. E5 and scratch are not repeated: a run depends on its seed and goal alone,
# so theirs are fig3_capacity_1m_sample_minmax's maximising-E5 and scratch runs on these
# goals; pair with
#   empower experiment compare results/fig3_capacity_1m_sample_minmax:maximising-E5 \
#       results/fig3_horizons_readings_sample_minmax:discounted
name: fig3_horizons_readings_sample_minmax
description: "REINFORCE: pre-training horizon n in {1, 3, 32} vs discounted (Figure 3 right) under sampled evaluation and min-max reward normalisation"
reduction: "5 seeds x 24 random goals (goal_seed 7) instead of every goal; 1M fine-tuning steps per goal instead of 16M"
map: paper
slip: 0.0
algorithm: reinforce
seeds: [0, 1, 2, 3, 4]
goals: 24
goal_seed: 7
pretrain_steps: 16000000
finetune_steps: 1000000
eval_every: 25000
eval_episodes: 5
eval_policy: sample
reward_normalisation: minmax
variants:
  - {name: E1, pretrain: maximising, empowerment: 1}
  - {name: E3, pretrain: maximising, empowerment: 3}
  - {name: E32, pretrain: maximising, empowerment: 32}
  - {name: discounted, pretrain: maximising, empowerment: discounted}

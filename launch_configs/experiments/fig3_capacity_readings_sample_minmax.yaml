# Does a reading flip Fig. 3 left's verdict (capacity-maximising vs capacity-achieving)?
# The two readings that narrowed the gap most, together: evaluation samples the policy
# (fig3_capacity_readings_sample.yaml) and min-max reward normalisation
# (fig3_capacity_readings_minmax.yaml). Only the maximising variant: normalisation does not
# change the capacity-achieving pre-training, whose sampled runs are in
# results/fig3_capacity_readings_sample (compare with `empower experiment compare`).
name: fig3_capacity_readings_sample_minmax
description: "REINFORCE: capacity-maximising (Figure 3 left) under two readings together: sampled evaluation and min-max reward normalisation"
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
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}

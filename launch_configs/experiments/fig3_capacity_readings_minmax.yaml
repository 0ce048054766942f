# Does a reading flip Fig. 3 left's verdict (capacity-maximising vs capacity-achieving)?
# One of five configs that differ from fig3_capacity_readings_paper.yaml in one setting only:
# min-max reward normalisation instead of E / max E. Same seeds, goals and budgets in all five.
# One variant only: the reward normalisation changes only the capacity-maximising pre-training; the other variants equal fig3_capacity_readings_paper's run for run.
name: fig3_capacity_readings_minmax
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left) under one reading: min-max reward normalisation instead of E / max E"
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
reward_normalisation: minmax
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}

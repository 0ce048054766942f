# Does a reading flip Fig. 3 left's verdict (capacity-maximising vs capacity-achieving)?
# One of five configs that differ from fig3_capacity_readings_paper.yaml in one setting only:
# π* by splitting each endpoint's mass over its first actions instead of BA's output. Same seeds, goals and budgets in all five.
# One variant only: π* changes only the capacity-achieving pre-training; the other variants equal fig3_capacity_readings_paper's run for run.
name: fig3_capacity_readings_split
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left) under one reading: π* by splitting each endpoint's mass over its first actions instead of BA's output"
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
pi_star: split
variants:
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}

# Does a reading flip Fig. 3 left's verdict (capacity-maximising vs capacity-achieving)?
# One of five configs that differ from fig3_capacity_readings_paper.yaml in one setting only:
# the paper's readings (the baseline of the four below). Same seeds, goals and budgets in all five.
# Its runs are also runs of fig3_capacity_1m (a run depends on its seed and goal alone), so
# its table can be read off that folder's evals.csv for these goals instead of running it.
name: fig3_capacity_readings_paper
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left) under one reading: the paper's readings (the baseline of the four below)"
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
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

# Does min-max normalisation change Fig. 3 right's verdict (too short and too long horizons help
# less; discounted does best)? E_32 on the paper map spans 0.47 % of its max: E / max E (the
# default) keeps that a near-constant reward, min-max stretches it to [0, 1].
# The same seeds and goals as fig3_horizons_1m's runs on these 24 goals, which are its baseline
# (a run depends on its seed and goal alone); scratch is not repeated (it has no pre-training).
name: fig3_horizons_readings_minmax
description: "REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted (Figure 3 right) with min-max reward normalisation"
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
  - {name: E1, pretrain: maximising, empowerment: 1}
  - {name: E3, pretrain: maximising, empowerment: 3}
  - {name: E5, pretrain: maximising, empowerment: 5}
  - {name: E32, pretrain: maximising, empowerment: 32}
  - {name: discounted, pretrain: maximising, empowerment: discounted}

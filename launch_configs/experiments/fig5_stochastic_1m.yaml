# fig5_stochastic at 1M fine-tuning steps per goal: the paper's protocol on the stochastic
# grid (p = 0.2; every goal of the 167-cell map x 5 seeds = 835 fine-tuning runs per
# variant), its budget per goal cut from 16M to 1M. Seed by seed, then merge:
#   empower experiment launch_configs/experiments/fig5_stochastic_1m.yaml --seeds S \
#       --out results/fig5_stochastic_1m-seeds-S
#   empower experiment merge results/fig5_stochastic_1m-seeds-* --out results/fig5_stochastic_1m
name: fig5_stochastic_1m
description: "Stochastic grid (p = 0.2), REINFORCE: 5-step empowerment pre-training vs scratch (Figure 5); the paper's protocol (every goal x 5 seeds = 835 runs per variant) at 1M fine-tuning steps per goal"
map: paper
reduction: "1M fine-tuning steps per goal instead of 16M; everything else is the paper's (167-cell map, every goal x 5 seeds, 16M pre-training)"
slip: 0.2
algorithm: reinforce
seeds: [0, 1, 2, 3, 4]
goals: all
pretrain_steps: 16000000   # paper: 16 envs x 1M steps
finetune_steps: 1000000
eval_every: 25000
eval_episodes: 5
variants:
  - {name: E5, pretrain: maximising, empowerment: 5}
  - {name: scratch, pretrain: none}

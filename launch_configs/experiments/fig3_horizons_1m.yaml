# fig3_horizons at 1M fine-tuning steps per goal: the paper's protocol (every goal of
# the 167-cell map x 5 seeds = 835 fine-tuning runs per variant), its budget
# per goal cut from 16M to 1M. About 835M env steps a variant: shard it,
#   empower experiment launch_configs/experiments/fig3_horizons_1m.yaml --shard i/N
# and join the shards with
#   empower experiment merge results/fig3_horizons_1m-shard-* --out results/fig3_horizons_1m
name: fig3_horizons_1m
description: "REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right); the paper's protocol (every goal x 5 seeds = 835 runs per variant) at 1M fine-tuning steps per goal"
map: paper
reduction: "1M fine-tuning steps per goal instead of 16M; everything else is the paper's (167-cell map, every goal x 5 seeds, 16M pre-training)"
slip: 0.0
algorithm: reinforce
seeds: [0, 1, 2, 3, 4]
goals: all
pretrain_steps: 16000000   # paper: 16 envs x 1M steps
finetune_steps: 1000000
eval_every: 25000
eval_episodes: 5
variants:
  - {name: E1, pretrain: maximising, empowerment: 1}
  - {name: E3, pretrain: maximising, empowerment: 3}
  - {name: E5, pretrain: maximising, empowerment: 5}
  - {name: E32, pretrain: maximising, empowerment: 32}
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

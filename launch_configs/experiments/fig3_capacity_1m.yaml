# fig3_capacity at 1M fine-tuning steps per goal: the paper's protocol (every goal of
# the 167-cell map x 5 seeds = 835 fine-tuning runs per variant), its budget
# per goal cut from 16M to 1M. About 835M env steps a variant: shard it,
#   empower experiment launch_configs/experiments/fig3_capacity_1m.yaml --shard i/N
# and join the shards with
#   empower experiment merge results/fig3_capacity_1m-shard-* --out results/fig3_capacity_1m
name: fig3_capacity_1m
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left); the paper's protocol (every goal x 5 seeds = 835 runs per variant) at 1M fine-tuning steps per goal"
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
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

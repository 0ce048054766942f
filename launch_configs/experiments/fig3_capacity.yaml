# REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left), at the paper's scale (SPEC §1.4-1.5). Needs a cluster:
# run shards with `empower experiment fig3_capacity.yaml --shard i/N` and join them
# with `empower experiment merge results/fig3_capacity-shard-* --out results/fig3_capacity`.
name: fig3_capacity
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left)"
map: paper
slip: 0.0
algorithm: reinforce
seeds: [0, 1, 2, 3, 4]
goals: all
pretrain_steps: 16000000   # paper: 16 envs x 1M steps
finetune_steps: 16000000
eval_every: 25000
eval_episodes: 5
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

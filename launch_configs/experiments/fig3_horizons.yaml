# REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right), at the paper's scale (SPEC §1.4-1.5). Needs a cluster:
# run shards with `empower experiment fig3_horizons.yaml --shard i/N` and join them
# with `empower experiment merge results/fig3_horizons-shard-* --out results/fig3_horizons`.
name: fig3_horizons
description: "REINFORCE: pre-training horizon n in {1, 3, 5, 32} vs discounted vs scratch (Figure 3 right)"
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
  - {name: E1, pretrain: maximising, empowerment: 1}
  - {name: E3, pretrain: maximising, empowerment: 3}
  - {name: E5, pretrain: maximising, empowerment: 5}
  - {name: E32, pretrain: maximising, empowerment: 32}
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

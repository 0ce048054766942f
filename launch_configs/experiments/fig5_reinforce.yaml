# Deterministic grid, REINFORCE: discounted-empowerment pre-training vs scratch (Figure 5), at the paper's scale (SPEC §1.4-1.5). Needs a cluster:
# run shards with `empower experiment fig5_reinforce.yaml --shard i/N` and join them
# with `empower experiment merge results/fig5_reinforce-shard-* --out results/fig5_reinforce`.
name: fig5_reinforce
description: "Deterministic grid, REINFORCE: discounted-empowerment pre-training vs scratch (Figure 5)"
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
  - {name: discounted, pretrain: maximising, empowerment: discounted}
  - {name: scratch, pretrain: none}

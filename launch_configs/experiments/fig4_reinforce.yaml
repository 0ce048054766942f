# Deterministic grid, REINFORCE: discounted-empowerment pre-training vs scratch (Figure 4), at the paper's scale (SPEC §1.4-1.5). Needs a cluster:
# run shards with `empower experiment fig4_reinforce.yaml --shard i/N` and join them
# with `empower experiment merge results/fig4_reinforce-shard-* --out results/fig4_reinforce`.
name: fig4_reinforce
description: "Deterministic grid, REINFORCE: discounted-empowerment pre-training vs scratch (Figure 4)"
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

# fig3_capacity_1m under the two readings that flip Fig. 3 left's verdict together
# (fig3_capacity_readings_sample_minmax.yaml, 5 seeds x 24 goals): evaluation samples the
# policy and the capacity-maximising reward is min-max normalised. Everything else is the
# paper's protocol at 1M fine-tuning steps per goal (every goal of the 167-cell map x
# 5 seeds = 835 runs per variant). Min-max changes only the maximising pre-training;
# sampled evaluation changes every variant's scores, so all three run. Seed by seed:
#   empower experiment launch_configs/experiments/fig3_capacity_1m_sample_minmax.yaml --seeds S
#   empower experiment merge results/fig3_capacity_1m_sample_minmax-seeds-* \
#       --out results/fig3_capacity_1m_sample_minmax
name: fig3_capacity_1m_sample_minmax
description: "REINFORCE: capacity-maximising vs capacity-achieving vs scratch (Figure 3 left), every goal x 5 seeds at 1M fine-tuning steps per goal, under sampled evaluation and min-max reward normalisation"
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
eval_policy: sample
reward_normalisation: minmax
variants:
  - {name: maximising-E5, pretrain: maximising, empowerment: 5}
  - {name: achieving-E5, pretrain: achieving, empowerment: 5}
  - {name: scratch, pretrain: none}

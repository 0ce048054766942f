# Parameters of the quickstart run, in ROS 2 params-file form (rcl loads it:
# `--ros-args --params-file`): `/**` applies to every node, `/**/<node>` to
# that node in any namespace (`<kind>`, `<node name>` and `/<ns>/<node>`
# sections work too).
/**:
  ros__parameters:
    map: paper
    slip: 0.0
    algorithm: reinforce
    # Pre-training reward: normalised discounted empowerment (λ 0.95, H 32).
    empowerment: discounted
    lambda: 0.95
    H: 32
    # Fine-tuning goal: the bottom-right corner of the bottom-right room.
    goal: [16, 13]
    seed: 1
    # Phases in order, as parallel arrays (a list of {name, steps, init,
    # reward} works too, but rcl cannot load it). `pretrain` trains on the
    # intrinsic reward, the others on the goal (`reward` left out: intrinsic
    # for a phase named pretrain only). `finetune` starts from the
    # pre-trained weights, `scratch` from random ones (the baseline).
    phases:
      name: [pretrain, finetune, scratch]
      steps: [1000000, 300000, 300000]
      init: [random, pretrain, random]
    env: {num_envs: 16, episode_length: 32, use_map_start: true}
    num_workers: 1
    eval_every: 25000
    # More episodes than the paper's 5, for smoother curves (evaluation is cheap).
    eval_episodes: 25
/**/learner:
  ros__parameters:
    checkpoint_every: 200
    worker_timeout_ms: 2000

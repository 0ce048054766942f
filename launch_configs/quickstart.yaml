# Quickstart: discounted-empowerment pre-training, then fine-tuning on a
# goal, and a scratch baseline on the same goal (REINFORCE, four_rooms).
# Every node is its own process; they talk over iceoryx2 shared memory.
#   cargo run --release -- launch launch_configs/quickstart.yaml
run_id: quickstart
runs_dir: runs
transport: {kind: iceoryx2, namespace: /empower}
params: quickstart_params.yaml
launch:
  - node: {pkg: empower, exec: recorder}
  - node: {pkg: empower, exec: reward}
  - node: {pkg: empower, exec: evaluator}
  - node: {pkg: empower, exec: env, name: env_0, param: [{name: worker_id, value: 0}]}
  - node: {pkg: empower, exec: learner, respawn: true}

# The quickstart with every node as a thread of one process (no IPC).
run_id: quickstart_local
runs_dir: runs
transport: {kind: local}
params: quickstart_params.yaml
launch:
  - node: {pkg: empower, exec: recorder}
  - node: {pkg: empower, exec: reward}
  - node: {pkg: empower, exec: evaluator}
  - node: {pkg: empower, exec: env, name: env_0, param: [{name: worker_id, value: 0}]}
  - node: {pkg: empower, exec: learner}

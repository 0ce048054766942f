# Three env worker processes feed one learner (each its own worker id and
# seed; 3 × 16 envs per update). A worker that stops answering delays an
# update by at most worker_timeout_ms.
run_id: multi_worker
runs_dir: runs
transport: {kind: iceoryx2, namespace: /empower}
params: multi_worker_params.yaml
launch:
  - node: {pkg: empower, exec: recorder}
  - node: {pkg: empower, exec: reward}
  - node: {pkg: empower, exec: evaluator}
  - node: {pkg: empower, exec: env, name: env_0, param: [{name: worker_id, value: 0}], respawn: true}
  - node: {pkg: empower, exec: env, name: env_1, param: [{name: worker_id, value: 1}], respawn: true}
  - node: {pkg: empower, exec: env, name: env_2, param: [{name: worker_id, value: 2}], respawn: true}
  - node: {pkg: empower, exec: learner, respawn: true}

# The quickstart over ROS 2 (RustDDS, localhost only): `ros2 topic list`
# on this machine shows /empower/* (domain 0).
run_id: quickstart_ros2
runs_dir: runs
transport: {kind: ros2, namespace: /empower}  # domain and discovery from ROS_DOMAIN_ID etc., else 0 and loopback only
params: quickstart_params.yaml
launch:
  - node: {pkg: empower, exec: recorder}
  - node: {pkg: empower, exec: reward}
  - node: {pkg: empower, exec: evaluator}
  - node: {pkg: empower, exec: env, name: env_0, param: [{name: worker_id, value: 0}]}
  - node: {pkg: empower, exec: learner, respawn: true}

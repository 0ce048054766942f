"""rcl loads a params file for one node (`--ros-args --params-file`), as
any ROS 2 node would; prints the node's parameters as JSON {name: value}
(the ones rclpy declares itself left out), or rcl's error and exit 1.

usage: rcl_params.py FILE NAMESPACE NAME
"""
import json
import sys

import rclpy
from rclpy.node import Node

path, ns, name = sys.argv[1:4]
try:
    rclpy.init(args=["--ros-args", "--params-file", path])
except Exception as e:  # rcl refuses the file
    print(f"rcl: {e}", file=sys.stderr)
    sys.exit(1)
node = Node(name, namespace=ns, automatically_declare_parameters_from_overrides=True)
out = {}
for n in node.list_parameters([], 0).names:
    if n in ("use_sim_time", "start_type_description_service"):
        continue
    v = node.get_parameter(n).value
    out[n] = v if isinstance(v, (bool, int, float, str)) else list(v)
print(json.dumps(out, sort_keys=True))
node.destroy_node()
rclpy.shutdown()

"""An rclpy node (Fast DDS) looks at the ROS 2 graph while an empower run
goes: for each node name given, the topics it publishes and subscribes, as
rclpy's graph API (what `ros2 node info` uses) reports them. Prints JSON
{node: {"pub": [...], "sub": [...]}} once every node shows publishers, or
what it saw when the time is up; under "rosout", the logger names heard
on /rosout (rcl_interfaces/msg/Log) and their lines.

usage: graph_probe.py NAMESPACE NODE[,NODE...] TIMEOUT_S
"""
import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import Log

ns, names, timeout = sys.argv[1], sys.argv[2].split(","), float(sys.argv[3])
rclpy.init()
probe = Node("empower_graph_probe")
logs = {}
probe.create_subscription(
    Log,
    "/rosout",
    lambda m: logs.setdefault(m.name, []).append(m.msg),
    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
               durability=DurabilityPolicy.TRANSIENT_LOCAL),
)
deadline = time.time() + timeout
seen = {}
while time.time() < deadline:
    seen = {}
    for n in names:
        try:
            pubs = probe.get_publisher_names_and_types_by_node(n, ns)
            subs = probe.get_subscriber_names_and_types_by_node(n, ns)
        except Exception:  # not discovered yet
            continue
        seen[n] = {"pub": sorted(t for t, _ in pubs), "sub": sorted(t for t, _ in subs)}
    heard = {k.rsplit(".", 1)[-1] for k in logs}
    if all(n in seen and seen[n]["pub"] for n in names) and set(names) <= heard:
        break
    rclpy.spin_once(probe, timeout_sec=0.1)
seen["rosout"] = logs
print(json.dumps(seen, sort_keys=True))
probe.destroy_node()
rclpy.shutdown()

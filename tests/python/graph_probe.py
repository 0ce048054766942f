"""An rclpy node (Fast DDS) looks at the ROS 2 graph while an empower run
goes: for each node name given, the topics it publishes and subscribes, as
rclpy's graph API (what `ros2 node info` uses) reports them. Prints JSON
{node: {"pub": [...], "sub": [...]}} once every node shows publishers and
every EXPECTED topic (NODE:pub|sub:TOPIC, comma-separated) is seen, or
what it saw when the time is up (discovery announces a node's endpoints
one by one, so "some publishers" is not yet "all of them"); under "rosout", the logger names heard
on /rosout (rcl_interfaces/msg/Log) and their lines; under "params", what
the first node's parameter services answer (`ros2 param list`, `get`,
`describe`, and a `set` that must be refused); under "lifecycle", what
every node's lifecycle services answer (`ros2 lifecycle get` and `list`:
its state, the transitions available from it, whether a `change_state`
is accepted: a `cleanup`, which none takes while active) and the transition events heard on the first node's
`transition_event`; under "grid", the latched nav_msgs/OccupancyGrid of
NAMESPACE/empowerment_grid.

usage: graph_probe.py NAMESPACE NODE[,NODE...] TIMEOUT_S [EXPECTED]
"""
import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import Log, Parameter, ParameterValue
from rcl_interfaces.srv import (DescribeParameters, GetParameters, GetParameterTypes,
                                ListParameters, SetParameters)
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState

ns, names, timeout = sys.argv[1], sys.argv[2].split(","), float(sys.argv[3])
expected = [e.split(":", 2) for e in sys.argv[4].split(",")] if len(sys.argv) > 4 else []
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
grids = []
probe.create_subscription(
    OccupancyGrid,
    f"{ns}/empowerment_grid",
    lambda m: grids.append({"width": m.info.width, "height": m.info.height,
                            "cells": len(m.data), "frame_id": m.header.frame_id,
                            "max": max(m.data)}),
    QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
               durability=DurabilityPolicy.TRANSIENT_LOCAL),
)
events = []
probe.create_subscription(
    TransitionEvent,
    f"{ns}/{names[0]}/transition_event",
    lambda m: events.append([m.start_state.label, m.transition.label, m.goal_state.label]),
    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE),
)
deadline = time.time() + timeout


clients = {}


def client_for(srv, name, node):
    """The client of a node's service, made once (each new client waits for
    its own discovery)."""
    key = (node, name)
    if key not in clients:
        clients[key] = probe.create_client(srv, f"{ns}/{node}/{name}")
    return clients[key]


def call(srv, name, request, node=None, until=None):
    """One service call, or None if the service is not found by `until`
    (default: the probe's deadline) or does not answer in 10 s."""
    client = client_for(srv, name, node or names[0])
    if not client.wait_for_service(timeout_sec=max(1.0, (until or deadline) - time.time())):
        return None
    future = client.call_async(request)
    rclpy.spin_until_future_complete(probe, future, timeout_sec=10.0)
    return future.result()


def plain(v):
    """A ParameterValue as a plain value, by its type."""
    field = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
             6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value",
             9: "string_array_value"}.get(v.type)
    return None if field is None else list(getattr(v, field)) if v.type >= 6 else getattr(v, field)


# Every lifecycle client is made now, so that their discovery goes on while
# the graph is looked at (made one by one later, 20 of them took more than
# 30 s on a loaded machine).
LIFECYCLE = [(GetState, "get_state"), (GetAvailableTransitions, "get_available_transitions"),
             (GetAvailableStates, "get_available_states"), (ChangeState, "change_state")]
for n in names:
    for srv, name in LIFECYCLE:
        client_for(srv, name, n)

# First the parameter services (the learner's run may be short).
params = {}
listed = call(ListParameters, "list_parameters", ListParameters.Request())
if listed is not None:
    params["list"] = sorted(listed.result.names)
    asked = ["seed", "algorithm", "goal", "env.num_envs", "phases.name", "phases.steps",
             "lambda", "no_such_parameter"]
    got = call(GetParameters, "get_parameters", GetParameters.Request(names=asked))
    params["get"] = {n: plain(v) for n, v in zip(asked, got.values)} if got else None
    types = call(GetParameterTypes, "get_parameter_types",
                 GetParameterTypes.Request(names=asked))
    params["types"] = dict(zip(asked, types.types)) if types else None
    desc = call(DescribeParameters, "describe_parameters",
                DescribeParameters.Request(names=["seed"]))
    params["read_only"] = [d.read_only for d in desc.descriptors] if desc else None
    value = ParameterValue(type=2, integer_value=7)
    done = call(SetParameters, "set_parameters",
                SetParameters.Request(parameters=[Parameter(name="seed", value=value)]))
    params["set"] = [r.successful for r in done.results] if done else None

# The graph, while the run goes.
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
    have = all(n in seen and t in seen[n][d] for n, d, t in expected)
    if all(n in seen and seen[n]["pub"] for n in names) and have and set(names) <= heard and grids:
        break
    rclpy.spin_once(probe, timeout_sec=0.1)
# The lifecycle services of every node (`ros2 lifecycle get NODE`).
lifecycle = {}
lc_start = time.time()
lc_deadline = lc_start + 30.0
for n in names:
    # A node is active once its run is under way: asked until it is (10 s).
    until = time.time() + 10.0
    got = call(GetState, "get_state", GetState.Request(), n, lc_deadline)
    while got is not None and got.current_state.label != "active" and time.time() < until:
        time.sleep(0.1)
        got = call(GetState, "get_state", GetState.Request(), n, lc_deadline)
    if got is None:
        continue
    trans = call(GetAvailableTransitions, "get_available_transitions",
                 GetAvailableTransitions.Request(), n, lc_deadline)
    states = call(GetAvailableStates, "get_available_states", GetAvailableStates.Request(),
                  n, lc_deadline)
    # A transition no node takes from `active` (pausing is tested apart).
    change = call(ChangeState, "change_state",
                  ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CLEANUP)), n,
                  lc_deadline)
    lifecycle[n] = {
        "state": [got.current_state.id, got.current_state.label],
        "transitions": sorted(t.transition.label for t in trans.available_transitions) if trans else None,
        "states": len(states.available_states) if states else None,
        "change_accepted": change.success if change else None,
    }

seen["rosout"] = logs
seen["params"] = params
rclpy.spin_once(probe, timeout_sec=0.1)
seen["lifecycle"] = lifecycle
seen["lifecycle_s"] = round(time.time() - lc_start, 2)  # of its 30 s
seen["events"] = events
seen["grid"] = grids[-1] if grids else None
print(json.dumps(seen, sort_keys=True))
probe.destroy_node()
rclpy.shutdown()

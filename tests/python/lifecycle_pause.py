"""An rclpy lifecycle client pauses an env worker of a running empower run
and resumes it, as `ros2 lifecycle set NODE deactivate` / `activate` would:
waits until NODE is active, asks `deactivate`, waits until it is inactive,
holds the pause for PAUSE_S seconds (also asking what a node refuses: an
`activate` of the learner, a second `deactivate`), asks `activate`, waits
until it is active again. Prints JSON of what each step answered and the
transition events heard on NODE's transition_event.

With MANAGED (a run launched with `lifecycle: managed`), it first brings
the run up as nav2's lifecycle manager does: for each node in order, waits
until it is `unconfigured`, asks `configure`, waits until it is
`inactive`; checks that the run stays held for HOLD_S seconds (every node
still inactive, what each says it published on /diagnostics, and no
latched empowerment grid yet); then asks each `activate` in
order and waits until it is `active`. Its answers go under "bringup".

usage: lifecycle_pause.py NAMESPACE NODE PAUSE_S [MANAGED,NODE,...] [HOLD_S]
"""
import json
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState

ns, node, pause = sys.argv[1], sys.argv[2], float(sys.argv[3])
managed = sys.argv[4].split(",") if len(sys.argv) > 4 else []
hold = float(sys.argv[5]) if len(sys.argv) > 5 else 2.0
rclpy.init()
probe = Node("empower_lifecycle_client")
events = []
probe.create_subscription(
    TransitionEvent, f"{ns}/{node}/transition_event",
    lambda m: events.append([m.start_state.label, m.transition.label, m.goal_state.label]),
    QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))


clients = {}


def call(srv, name, request, who=node, timeout=30.0):
    """One service call; a client is made once per node and service (each
    new client waits for its own discovery)."""
    if (who, name) not in clients:
        clients[(who, name)] = probe.create_client(srv, f"{ns}/{who}/{name}")
    client = clients[(who, name)]
    if not client.wait_for_service(timeout_sec=timeout):
        return None
    future = client.call_async(request)
    rclpy.spin_until_future_complete(probe, future, timeout_sec=10.0)
    return future.result()


# The clients first: their discovery goes on while the nodes come up.
for who in set([node, "learner"] + managed):
    for srv, name in [(GetState, "get_state"), (ChangeState, "change_state")]:
        clients[(who, name)] = probe.create_client(srv, f"{ns}/{who}/{name}")
# What each node says it published (its status on /diagnostics).
published = {}


def heard(array):
    for st in array.status:
        values = {kv.key: kv.value for kv in st.values}
        if "published" in values:
            published[st.name.rsplit("/", 1)[-1]] = values["published"]


probe.create_subscription(DiagnosticArray, "/diagnostics", heard,
                          QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
# The reward node's latched empowerment grid (it is sent once the node is
# active, and kept for late subscribers).
grids = []
probe.create_subscription(OccupancyGrid, f"{ns}/empowerment_grid", lambda m: grids.append(1),
                          QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.TRANSIENT_LOCAL))


def state(who=node):
    r = call(GetState, "get_state", GetState.Request(), who)
    return r.current_state.label if r else None


def until(label, seconds, who=node):
    end = time.time() + seconds
    while time.time() < end:
        if state(who) == label:
            return True
        rclpy.spin_once(probe, timeout_sec=0.05)
    return False


def bringup():
    """nav2's lifecycle manager, by hand: configure all, then activate all."""
    up = {"unconfigured": [until("unconfigured", 60.0, n) for n in managed],
          "configure": [change(Transition.TRANSITION_CONFIGURE, n) for n in managed],
          "inactive": [until("inactive", 30.0, n) for n in managed]}
    # Every node configured: still held, and nothing trains.
    end = time.time() + hold
    while time.time() < end:
        rclpy.spin_once(probe, timeout_sec=0.1)
    up["held"] = [state(n) for n in managed]
    up["published_while_held"] = dict(published)
    up["grids_while_held"] = len(grids)
    up["activate"] = [change(Transition.TRANSITION_ACTIVATE, n) for n in managed]
    up["active"] = [until("active", 30.0, n) for n in managed]
    end = time.time() + 10.0
    while not grids and time.time() < end:
        rclpy.spin_once(probe, timeout_sec=0.1)
    up["grids_once_active"] = len(grids)
    return up


def change(tid, who=node):
    r = call(ChangeState, "change_state", ChangeState.Request(transition=Transition(id=tid)), who)
    return r.success if r else None


out = {"bringup": bringup()} if managed else {}
out["active_first"] = until("active", 60.0)
out["deactivate"] = change(Transition.TRANSITION_DEACTIVATE)
out["inactive"] = until("inactive", 10.0)
out["second_deactivate"] = change(Transition.TRANSITION_DEACTIVATE)
out["learner_activate"] = change(Transition.TRANSITION_ACTIVATE, "learner")
end = time.time() + pause
while time.time() < end:
    rclpy.spin_once(probe, timeout_sec=0.1)
out["still_inactive"] = state()
out["activate"] = change(Transition.TRANSITION_ACTIVATE)
out["active_again"] = until("active", 10.0)
for _ in range(10):
    rclpy.spin_once(probe, timeout_sec=0.05)
out["events"] = events
print(json.dumps(out))
probe.destroy_node()
rclpy.shutdown()

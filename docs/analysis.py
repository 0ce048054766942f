"""A recorded run, analysed in Python: reads a run folder as a rosbag2 bag
with `rosbags` (no ROS install, no empower code), turns the evaluations and
the training statistics into tables, prints the launcher's summary table
again from the bag, reads the recorded weights (float32 or half precision)
as NumPy arrays, and redraws the learning curve with matplotlib.

    pip install rosbags matplotlib
    python docs/analysis.py runs/quickstart [curve.png]

The message types are read from the bag itself: every `empower_msgs` type
is stored in it with its full `.msg` text.
"""
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

EVAL = "empower_msgs/msg/EvalResult"
STATS = "empower_msgs/msg/TrainStats"
WEIGHTS = "empower_msgs/msg/PolicyWeights"


def read_tables(folder):
    """The run's evaluations and training statistics, as lists of dicts,
    and its recorded weights: (policy_version, phase, float32 array) per
    message, whichever precision they travelled in."""
    store = get_typestore(Stores.ROS2_KILTED)
    evals, stats, weights = [], [], []
    with Reader(Path(folder)) as reader:
        # Our types are not in the store: register them from the bag.
        types = {}
        for c in reader.connections:
            if c.msgtype not in store.types and c.msgdef.data:
                types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(types)
        wanted = [c for c in reader.connections if c.msgtype in (EVAL, STATS, WEIGHTS)]
        for c, _t, raw in reader.messages(connections=wanted):
            m = store.deserialize_cdr(raw, c.msgtype)
            if c.msgtype == WEIGHTS:
                if m.phase != "done":
                    weights.append((m.policy_version, m.phase, values(m)))
                continue
            row = {k: getattr(m, k) for k in m.__dataclass_fields__ if k != "header"}
            row["run_id"] = m.header.run_id
            (evals if c.msgtype == EVAL else stats).append(row)
    return evals, stats, weights


def values(w):
    """A PolicyWeights message's values as float32: `data`, or the
    binary16 bit patterns of `data_f16` widened (bags recorded before that
    field have only `data`)."""
    half = getattr(w, "data_f16", None)
    if half is not None and len(half):
        return np.asarray(half, dtype=np.uint16).view(np.float16).astype(np.float32)
    return np.asarray(w.data, dtype=np.float32)


def summary(evals):
    """Per phase, in order of appearance: evaluations, final return,
    final return / optimal, AUC (mean return / optimal over the phase's
    evaluations), one row per evaluation point (the latest result)."""
    points = defaultdict(dict)
    for e in evals:
        points[e["phase"]][e["phase_env_steps"]] = e
    rows = []
    for phase, by_step in points.items():
        curve = [by_step[s] for s in sorted(by_step)]
        auc = sum(e["fraction_of_optimal"] for e in curve) / len(curve)
        last = curve[-1]
        rows.append((phase, len(curve), last["mean_return"], last["fraction_of_optimal"], auc))
    return rows


def main():
    folder = sys.argv[1]
    out = sys.argv[2] if len(sys.argv) > 2 else str(Path(folder) / "curves_python.png")
    evals, stats, weights = read_tables(folder)
    if not evals:
        sys.exit(f"{folder}: no evaluations recorded")
    print(f"{len(evals)} evaluations, {len(stats)} training statistics")
    if weights:
        n = len(weights[-1][2])
        print(f"{len(weights)} weights messages recorded, {n} float32 values each")
    print(f"{'phase':<12} {'evals':>8} {'final return':>14} {'final/optimal':>14} {'AUC (/optimal)':>16}")
    for phase, n, ret, frac, auc in summary(evals):
        print(f"{phase:<12} {n:>8} {ret:>14.3f} {frac:>14.3f} {auc:>16.3f}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    phases = defaultdict(dict)
    for e in evals:
        phases[e["phase"]][e["phase_env_steps"]] = e["fraction_of_optimal"]
    for phase, by_step in phases.items():
        xs = sorted(by_step)
        ax.plot(xs, [by_step[x] for x in xs], label=phase, linewidth=2)
    ax.set_xlabel("environment steps of the phase")
    ax.set_ylabel("return / optimal")
    ax.set_title(f"{Path(folder).name}: evaluation return / optimal")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(out)


if __name__ == "__main__":
    main()

"""Decodes every message of an MCAP bag with the independent Python readers
(mcap + mcap-ros2-support) and prints {topic: count} as JSON; exits non-zero
if any message fails to decode."""
import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

counts = {}
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for _schema, channel, _message, msg in reader.iter_decoded_messages():
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.topic == "/diagnostics":
            # The statuses carry the lifecycle keys.
            keys = {kv.key for s in msg.status for kv in s.values}
            assert {"run_id", "node", "state"} <= keys, keys
        if _schema.name == "nav_msgs/msg/OccupancyGrid":
            assert msg.info.width * msg.info.height == len(msg.data), msg.info
            assert msg.header.frame_id == "map"
        if _schema.name.startswith("empower_msgs/") and msg.header.run_id:
            # A run's messages (not a test's hand-made ones): what
            # message_filters and Foxglove read from any header.
            assert msg.header.stamp.sec > 0, msg.header
            maps = ("empower_msgs/msg/GridMap", "empower_msgs/msg/EmpowermentMap")
            assert msg.header.frame_id == ("map" if _schema.name in maps else ""), msg.header
print(json.dumps(counts, sort_keys=True))

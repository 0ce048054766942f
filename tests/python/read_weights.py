"""Reads every half-precision weights message of an MCAP bag with the
independent Python readers (mcap + mcap-ros2-support, the schema from the
bag), widens its data_f16 to float32 with CPython's own binary16 codec
(`struct`'s "e" format), and writes the float32 values' little-endian bytes
to OUT/v<version>_<seq>.f32; prints {"files": n, "values": total} as JSON.
Exits non-zero if a message carries both data and data_f16, or a length
that disagrees with its shapes."""
import json
import struct
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

out = Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
files, values = 0, 0
with open(sys.argv[1], "rb") as f:
    reader = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, _channel, _message, msg in reader.iter_decoded_messages():
        if schema.name != "empower_msgs/msg/PolicyWeights" or msg.phase == "done":
            continue
        half = list(msg.data_f16)
        n = sum(s.rows * s.cols for s in msg.shapes)
        assert len(msg.data) == 0, f"v{msg.policy_version}: data has {len(msg.data)} values"
        assert len(half) == n, f"v{msg.policy_version}: {len(half)} halves, shapes need {n}"
        wide = struct.unpack(f"<{n}e", struct.pack(f"<{n}H", *half))
        name = f"v{msg.policy_version}_{msg.header.seq}.f32"
        (out / name).write_bytes(struct.pack(f"<{n}f", *wide))
        files, values = files + 1, values + n
print(json.dumps({"files": files, "values": values}))

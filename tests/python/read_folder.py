"""Opens a run folder as a rosbag2 bag with the independent `rosbags`
reader (its metadata.yaml and every bag file it lists) and prints, as JSON,
the messages read per topic and the counts the metadata declares; exits
non-zero if the folder cannot be opened."""
import json
import sys
from pathlib import Path

from rosbags.rosbag2 import Reader
from rosbags.rosbag2.reader import DirectoryReader

read = {}
with Reader(Path(sys.argv[1])) as reader:
    declared = {c.topic: c.msgcount for c in reader.connections}
    total = reader.message_count
    for connection, _timestamp, _rawdata in reader.messages():
        read[connection.topic] = read.get(connection.topic, 0) + 1
    # A folder must be read as a rosbag2 directory, through metadata.yaml.
    assert isinstance(reader.storage, DirectoryReader), type(reader.storage)
    files = [f["path"] for f in reader.storage.files]
print(json.dumps({"read": read, "declared": declared, "total": total, "files": files}, sort_keys=True))

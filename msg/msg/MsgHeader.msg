# Carried first by every empower message. Its first two fields are those of
# std_msgs/Header (stamp, frame_id), in the same order, so tools that look
# for msg.header.stamp and msg.header.frame_id (message_filters, Foxglove's
# time alignment) find them; the run's own fields follow.

# Wall-clock time of publication.
builtin_interfaces/Time stamp
# Coordinate frame of the data: "map" (the gridworld's cells) for maps and
# grids, empty otherwise.
string frame_id
# Identifies one run, so that two runs can share a DDS domain.
string run_id
# Name of the publishing node (e.g. "env_0", "learner").
string publisher
# Per-publisher sequence number, counting from 0 without gaps.
uint64 seq

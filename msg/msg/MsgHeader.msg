# Carried first by every empower message.

# Wall-clock time of publication.
builtin_interfaces/Time stamp
# Identifies one run, so that two runs can share a DDS domain.
string run_id
# Name of the publishing node (e.g. "env_0", "learner").
string publisher
# Per-publisher sequence number, counting from 0 without gaps.
uint64 seq

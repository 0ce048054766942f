# The policy network's rows an env worker computed while acting on one
# weights version (one-hot policies: per distinct state, its hidden
# activations after the first layer's, logits, log-softmax and softmax; the
# first layer's are a lookup). A learner holding those weights takes them
# instead of computing them again, after recomputing one of them to check
# that they match. Published only over transports whose nodes share one
# host's memory (local, iceoryx2), and not recorded.

MsgHeader header
uint32 worker_id
# Version of the policy weights the rows were computed from.
uint64 policy_version
string phase
# Floats in one row.
uint32 row_len
# The states, each once, in the order they were first visited.
uint32[] states
# The rows of states, one after the other (states.size() * row_len values).
float32[] rows

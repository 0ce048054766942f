# Flat network parameters (latched, keep-last 1 on /empower/policy).

MsgHeader header
uint64 policy_version
# Total environment steps of the run when these weights were made.
uint64 env_steps
# Environment steps of the current phase.
uint64 phase_env_steps
# "reinforce", "actor_critic", "ppo", ...
string algorithm
# "pretrain", "finetune", ...; "done" ends the run (no shapes, no data).
string phase
# The learner asks for an evaluation of these weights (an evaluation point
# of the phase); the evaluator answers with an EvalResult of this version.
bool evaluate
# How data lays out the network's tensors (each rows x cols, column-major):
# "mlp-v1": every weight tensor is inputs x outputs, each followed by its
#   1 x outputs bias (a CNN's convolutions first);
# "rows-v1": one MLP of n layers (2n tensors, weight then bias) whose first
#   and hidden weight tensors are outputs x inputs (transposed: one input's
#   weights contiguous) and whose output layer is inputs x outputs; what the
#   learner's one-hot nets store, sent without a transpose.
string layout
# Architecture: one shape per tensor, in order; data is their concatenation.
LayerShape[] shapes
# The values, float32 (empty when they travel in data_f16).
float32[] data
# XXH64 (seed 0) of the little-endian bytes of the float32 values a receiver
# acts on (data, or data_f16 widened); receivers reject a mismatch.
uint64 checksum
# The values in half precision (the run's weights_precision: f16): IEEE 754
# binary16 bit patterns, each the learner's float32 value rounded to nearest
# (ties to even); receivers widen them to float32 (exact), and data is then
# empty. Empty with float32 data, and absent from bags recorded before it.
uint16[] data_f16

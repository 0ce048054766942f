# What one learner update reports (on /empower/stats).

MsgHeader header
uint64 policy_version
uint64 env_steps
# Environment steps of the current phase.
uint64 phase_env_steps
string phase
uint32 transitions
# The metrics carry CleanRL's names, less the prefix a field cannot hold:
# losses/policy_loss, losses/value_loss, losses/entropy, charts/SPS,
# charts/episodic_return.
float32 policy_loss
float32 value_loss
float32 entropy
# Environment steps per second of the learner (charts/SPS).
float64 sps
# Mean return of the episodes finished in the batches of this update.
float64 episodic_return
# The batches this update trained on, one entry per batch: the worker, its
# env_steps (with the worker, the batch's identity) and its policy_version
# (older than policy_version by at most max_policy_lag).
uint32[] batch_workers
uint64[] batch_env_steps
uint64[] batch_versions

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

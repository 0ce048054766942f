# What one learner update reports (on /empower/stats).

MsgHeader header
uint64 policy_version
uint64 env_steps
# Environment steps of the current phase.
uint64 phase_env_steps
string phase
uint32 transitions
float32 policy_loss
float32 value_loss
float32 entropy
float64 env_steps_per_sec
# Mean return of the episodes finished in the batches of this update.
float64 mean_episode_return

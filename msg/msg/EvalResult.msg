# One evaluation of the policy (on /empower/eval).

MsgHeader header
uint64 policy_version
uint64 env_steps
# Environment steps of the current phase.
uint64 phase_env_steps
string phase
uint32 episodes
float64 mean_return
# Optimal return over the same start distribution (value iteration).
float64 optimal_return
float64 fraction_of_optimal
# NaN without a goal.
float64 success_rate
float64 episode_length

# Experience of one env worker: num_envs x steps transitions, time-major
# (index t * num_envs + i).

uint8 REWARD_RAW=0
uint8 REWARD_INTRINSIC=1
uint8 REWARD_EXTRINSIC=2

MsgHeader header
uint32 worker_id
# Version of the policy weights that chose the actions.
uint64 policy_version
# This worker's environment steps after this batch.
uint64 env_steps
# "pretrain" or "finetune".
string phase
uint32 num_envs
uint32 steps
# REWARD_RAW from env; the reward node rewrites rewards and sets the kind.
uint8 reward_kind
uint32[] states
# Goal state of each transition, -1 if none.
int32[] goals
uint8[] actions
float32[] rewards
bool[] dones
# State reached by each transition (before a time-limit reset).
uint32[] next_states
# States after the last step, one per env (for bootstrapping).
uint32[] last_states
int32[] last_goals
# Returns of the episodes that ended inside this batch.
float64[] episode_returns
# log mu(a_t|s_t): each action's log-probability under the weights that
# chose it (policy_version), one per transition; sent when the run allows a
# policy lag (max_policy_lag > 0), for the learner's importance weights;
# empty otherwise.
float32[] behaviour_log_probs

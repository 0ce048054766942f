# Empowerment of every free cell (latched on /empower/empowerment_map).

uint8 KIND_N_STEP=0
uint8 KIND_DISCOUNTED=1

MsgHeader header
string map_name
float64 slip
# "bits" or "nats".
string units
# KIND_N_STEP (horizon = n) or KIND_DISCOUNTED (horizon = H, with discount).
uint8 kind
uint32 horizon
# The lambda of discounted empowerment, sum over k of lambda^k E_(k+1)
# ("lambda" itself is a Python keyword, so the field is named discount).
float64 discount
# Free cells in state order.
uint32[] cell_rows
uint32[] cell_cols
# Value, and certified bounds (equal to the value where it is exact).
float64[] values
float64[] lower
float64[] upper
# The reward the pre-training uses: values normalised to [0, 1].
float64[] reward

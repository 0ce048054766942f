# The gridworld (latched on /empower/grid_map).

MsgHeader header
# Map name ("paper", "four_rooms", or a file name).
string name
uint32 rows
uint32 cols
# rows * cols cells, row-major; 1 = wall, 0 = free.
uint8[] walls
# Probability of slipping +-90 degrees (p/2 each side).
float64 slip
# Start cell, or -1 if the map has none (uniform starts).
int32 start_row
int32 start_col

# hil_msgs/msg/MoveInfo: one executed move of the program, published as the move ends.

std_msgs/Header header
# index into the program's instructions
uint32 index
# MOVJ, MOVL, MOVC ...
string kind
# program line, -1 when unknown
int32 line
builtin_interfaces/Time start_time
builtin_interfaces/Time end_time
# commanded TCP pose at the start and at the end (world)
geometry_msgs/Pose start
geometry_msgs/Pose end
# path length (m, 0 for MOVJ) and TCP rotation (rad)
float64 length
float64 angle
# what limited the path speed, and that limit (m/s, NaN when none)
string binding
float64 velocity
# how the move was synchronised: path, phase, joint
string sync
# largest distance of the nominal command from the move's straight line (m, MOVL)
float64 max_line_deviation

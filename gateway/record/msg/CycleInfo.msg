# hil_msgs/msg/CycleInfo: what the controller did in one control cycle, for plots of timing and bus use.

uint8 KIND_NONE=0
uint8 KIND_MOVJ=1
uint8 KIND_MOVL=2
uint8 KIND_MOVC=3
uint8 KIND_DWELL=4
uint8 KIND_OTHER=255

uint8 SEGMENT_NONE=0
uint8 SEGMENT_LINE=1
uint8 SEGMENT_ARC=2
uint8 SEGMENT_BLEND=3
uint8 SEGMENT_JOINT=4
uint8 SEGMENT_PLANNING=5
uint8 SEGMENT_OTHER=255

std_msgs/Header header
# index of the program instruction being executed, -1 when idle
int32 move
# KIND_* of that instruction
uint8 kind
# SEGMENT_* of the path being followed
uint8 segment
# welding arc on
bool arc_on
# nominal path travelled since the start by Cartesian moves (m)
float64 path_distance
# seam frames that arrived too late to be used in this cycle
uint32 late_frames
# wall-clock time the controller spent computing this cycle (s)
float64 compute_time
# wall-clock time since the first cycle (s): simulated over wall time is the real-time factor
float64 wall_time
# frames on the bus in this cycle (both directions, as seen by the master)
uint32 frames
# bus bits of those frames without stuffing, and with worst-case stuffing (incl. intermission)
uint32 bus_bits
uint32 bus_bits_worst

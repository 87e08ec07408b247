# hil_msgs/msg/DriveStatus: the CiA-402 drives of a run, one entry per node, published every control cycle.
# The arrays run in drive order (the robot's joint order); all have the same length.

uint8 STATE_NOT_READY=0
uint8 STATE_SWITCH_ON_DISABLED=1
uint8 STATE_READY_TO_SWITCH_ON=2
uint8 STATE_SWITCHED_ON=3
uint8 STATE_OPERATION_ENABLED=4
uint8 STATE_QUICK_STOP_ACTIVE=5
uint8 STATE_FAULT_REACTION_ACTIVE=6
uint8 STATE_FAULT=7
uint8 STATE_UNKNOWN=255

std_msgs/Header header
# CANopen node ids
uint8[] node_id
# statusword 0x6041 as the master received it
uint16[] statusword
# modes of operation display 0x6061 (8 = cyclic synchronous position)
int8[] mode
# the CiA-402 state the statusword shows (STATE_* above)
uint8[] state
# following error, link side (rad): commanded minus actual position
float64[] following_error
# last error code (0x603F / EMCY), 0 when none
uint16[] error_code

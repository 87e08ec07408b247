# hil_msgs/msg/SeamFrame: one measurement of a laser seam sensor (one laser profile).
#
# Measuring frame (header.frame_id): it lies in the laser plane at the sensor's look-ahead distance,
#   x along the direction of travel, y lateral (to the left when looking along x), z away from the
#   workpiece (towards the sensor). Its origin (lateral 0, height 0) is the nominal seam point, so
#   lateral/height are the seam's deviation from where the program expects it.
# header.stamp is the capture time of the profile (not the time of sending or recording): pair it with
# the sensor pose at that instant. A recorder's log time may be later by the sensor latency.
# All lengths in metres (SI), never millimetres.

uint8 JOINT_UNKNOWN=0
uint8 JOINT_FILLET=1
uint8 JOINT_BUTT=2
uint8 JOINT_V_GROOVE=3
uint8 JOINT_LAP=4

std_msgs/Header header
# frame counter of the sensor; increases by one per profile, also over invalid frames
uint32 seq
# seam position along the measuring frame's y (m)
float64 lateral
# seam position along the measuring frame's z (m)
float64 height
# confidence of the measurement, 0 (none) .. 1 (best)
float32 quality
# false when the profile gave no seam (dropout, occlusion, fit failed); lateral/height are then NaN
bool valid
# one of the JOINT_* constants
uint8 joint_type
# joint opening (m): butt joint: distance between the plate edges; V-groove: width of the groove at
# the plate surface; 0 for fillet and lap joints
float32 gap

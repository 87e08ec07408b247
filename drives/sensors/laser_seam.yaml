# Laser line-triangulation seam sensor on the torch (the default sensor of `hil run`).
# Shop units, as in weld programs: mm, ms, Hz, deg. Loaded by drives.sensors.SensorDescription.
name: laser_seam
node_id: 0x20                # CANopen node of the sensor (heartbeat 0x720, TPDOs 0x1A0 / 0x2A0)
rate: 200                    # Hz: profiles evaluated per second
latency: 10                  # ms: capture -> frame on the bus (exposure readout + profile evaluation)
look_ahead: 40               # mm: the laser line lies this far ahead of the TCP, along the mounting frame's x
mounting:                    # the travel frame at the torch: x along travel, y to the left, z away from the work
  relative_to: tcp           # tcp or flange
  xyz: [0, 0, 0]             # mm
  rpy: [155, 0, 90]          # deg: TCP y is the travel direction of the demo's first seam; the 25 deg work
                             # angle of its torch is taken out so that height is along the plate normal
field_of_view:               # what the camera sees of the laser line around the nominal seam point
  lateral: [-15, 15]         # mm, along the measuring frame's y
  height: [-20, 20]          # mm, along its z
noise: {lateral: 0.01, height: 0.01}   # mm, 1 sigma: the sensor's own repeatability, added to each profile
seed: 0                      # of that noise: runs repeat exactly

# Where every vehicle of a fleet is, once per control step: what each AGV's traffic rule reads
# (apds_ros2/fleet/traffic.py) to keep its distance from the others.
# Published by the ECS simulator on /ecs/fleet at every step of a fleet's run (never for the
# course's one AGV); all arrays hold one entry per vehicle, in vehicle order.

float64 time          # s of simulation time of the poses
uint8[] vehicle       # 1..N
float64[] x           # ft, screen frame (course y down)
float64[] y           # ft
float64[] theta       # rad, heading
float64[] s           # ft, arc length of the projection on the track's centreline

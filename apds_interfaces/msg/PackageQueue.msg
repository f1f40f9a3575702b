# The whole package queue, oldest request first: every package requested and not yet
# delivered, the one on the AGV included.
# Published by the ECS simulator on /request, on every change and periodically (the course's
# List of Dictionary), and by the ros_shim bridge from a course simulator.

float64 time                  # seconds of simulation time when the queue was read
PackageRequest[] packages

# One package to carry from the pickup station to a house.
# Published by the ECS simulator (inside PackageQueue on /request) and by anyone asking for a
# delivery on /addRequest (there with id = ID_UNASSIGNED: the simulator assigns the id).
# The scheduling service stamps arrival_time when the id first appears in the queue.

uint32 ID_UNASSIGNED = 0

uint32 id               # unique within one run; ID_UNASSIGNED on /addRequest
uint32 house_number     # the destination house (1, 2, 3 on the course track)
float64 location_x      # destination x, feet, screen frame (origin top-left, x right)
float64 location_y      # destination y, feet, screen frame (y down)
float64 delivery_time   # seconds the AGV must stand at the house to drop the package off
float64 deadline        # seconds of simulation time by which it should be dropped off
float64 arrival_time    # seconds of simulation time it entered the queue; NaN when not yet known

# Ask the ECS to load a package from the pickup station onto the AGV.
# Published by the delivery service on /pickup when the AGV is at the pickup station.
# The ECS refuses (and says why on /ecs/events) when the AGV is more than 45 ft from the
# station, already carries a package, or the id is not in the queue.

uint32 id          # the package to load
float64 time       # seconds of simulation time when the DS asked
uint8 vehicle      # a fleet's vehicle to load (1..N); 0 = the course's one AGV (vehicle 1)

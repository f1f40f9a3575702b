# Report that a package has been dropped off at its house.
# Published by the delivery service on /delivered after the AGV has stood at the house for
# the package's delivery_time. The ECS refuses a report for a package not on the AGV, away
# from its house (over 45 ft) or before delivery_time has passed, and says why on /ecs/events.

uint32 id          # the delivered package
float64 time       # seconds of simulation time of the drop-off, as the DS saw it
uint8 vehicle      # a fleet's vehicle that dropped it off (1..N); 0 = the one AGV (vehicle 1)

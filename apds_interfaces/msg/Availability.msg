# The AGV is back at the pickup station, empty, and can take the next package.
# Published by the delivery service on /apds/available (latched: the SS that becomes active
# after an algorithm switch reads the latest one); consumed by the scheduling service.

bool available              # true: the AGV waits at the station; false: a delivery is under way
uint32 last_delivered_id    # the package delivered last, PackageRequest.ID_UNASSIGNED if none
float64 time                # seconds of simulation time of this report
uint8 vehicle               # a fleet's vehicle reporting (1..N); 0 = the one AGV (vehicle 1)

# Something the ECS simulator decided: a package arrived, was picked up or delivered, a
# request was refused (with the reason), the AGV left the track, the algorithm changed.
# Published by the ECS simulator on /ecs/events (reliable, kept), never silently skipped.

uint8 KIND_ARRIVED = 0
uint8 KIND_PICKED_UP = 1
uint8 KIND_DELIVERED = 2
uint8 KIND_REFUSED = 3         # a request, pickup or delivery was refused: see reason
uint8 KIND_OFF_TRACK = 4       # |e(t)| went beyond the off-track limit
uint8 KIND_BACK_ON_TRACK = 5
uint8 KIND_ALGORITHM = 6       # the scheduling algorithm was switched: see detail
uint8 KIND_RUN_COMPLETE = 7    # the scenario ended; the results file is written
uint8 KIND_SAFETY = 8          # a fleet: two vehicles closer than the safety distance
uint8 KIND_STALL = 9           # a fleet: no progress for the judge's stall time

uint8 kind
uint32 package_id      # PackageRequest.ID_UNASSIGNED when no package is concerned
string topic           # the topic whose message caused the event, empty if none
string reason          # why, for refusals; empty otherwise
string detail          # free text: algorithm name, results path, ...
float64 time           # seconds of simulation time
uint8 vehicle          # a fleet's vehicle concerned (1..N); 0 = none, or the one AGV

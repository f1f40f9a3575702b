# The delivery service's current phase, for watchers (progress display, tests).
# Published by the delivery service on /apds/ds/state after every change of phase.

string PHASE_AT_STATION = "at_station"
string PHASE_TO_HOUSE = "to_house"
string PHASE_DELIVERING = "delivering"
string PHASE_RETURNING = "returning"

string phase
uint32 package_id          # the package on board, PackageRequest.ID_UNASSIGNED if none
uint32 delivered_count     # packages this DS has reported delivered since start
float64 time               # seconds of simulation time

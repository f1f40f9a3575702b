# The delivery service's current phase, for watchers (progress display, tests), and its
# checkpoint: everything a restarted DS needs to resume the delivery under way.
# Published by the delivery service on /apds/ds/state (latched) whenever any field below
# changes. The lifecycle manager keeps the latest and hands it to a restarted DS through
# ~/load_checkpoint (SetDeliveryStatus) before activating it (docs/reliability.md); the active
# SS reads it to notice a selection the DS never received.

string PHASE_AT_STATION = "at_station"
string PHASE_TO_HOUSE = "to_house"
string PHASE_DELIVERING = "delivering"
string PHASE_RETURNING = "returning"

string phase
uint32 package_id          # the package on board, PackageRequest.ID_UNASSIGNED if none
uint32 delivered_count     # packages this DS (and the ones it was restored from) reported delivered
float64 time               # seconds of simulation time

# --- checkpoint -----------------------------------------------------------------------------
PackageRequest package     # the package on board in full; id ID_UNASSIGNED if none
PackageRequest waiting     # a selection kept for after the delivery; id ID_UNASSIGNED if none
bool announced             # availability told since the AGV last arrived at the station
uint32 seq                 # the last AgvCommand.seq sent (a restarted DS continues from it)
uint32 last_delivered_id   # the package delivered last, PackageRequest.ID_UNASSIGNED if none
uint32 reports             # /delivered reports sent for the package on board
float64 reported_at        # seconds of simulation time of the last report; NaN if none

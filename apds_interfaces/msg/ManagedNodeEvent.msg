# A change in the health of a node the lifecycle manager manages: found lost, brought back,
# answering again. Published by the lifecycle manager on /apds/lifecycle/events (reliable,
# volatile, deep), so that whoever supervises the nodes (the one-process-per-node supervisor,
# tests, a dashboard) learns it from a message, not from the manager's log text.

uint8 KIND_LOST = 0            # missed heartbeat_misses health checks in a row, or restarted
uint8 KIND_RESPAWNED = 1       # a fresh node in its place is back where bring-up left it
uint8 KIND_ANSWERS_AGAIN = 2   # it was only slow: nothing was done
uint8 KIND_RESPAWN_FAILED = 3  # it could not be brought back: see reason

uint8 kind
string node                    # the managed node's name, e.g. "ds"
string reason                  # why it was found lost, or why it could not be brought back
string detail                  # RESPAWNED: "active" or "configured" (the idle SS), checkpoint
float64 since_lost             # RESPAWNED / ANSWERS_AGAIN: wall s since it was found lost
builtin_interfaces/Time stamp  # wall clock (system time) of the manager when it decided

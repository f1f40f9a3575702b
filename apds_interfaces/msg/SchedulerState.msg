# Everything a scheduling service knows: handed from the outgoing SS node to the incoming one
# when /algorithm switches between FCFS and EDF, so that no package is lost or selected twice.

PackageRequest[] pending     # waiting packages, arrival_time stamped, in arrival order
uint32[] dispatched_ids      # packages already selected (never to be selected again)
bool agv_available           # whether the DS last said the AGV is available
uint8[] free_vehicles        # a fleet: the free vehicles, first free first (empty: one AGV)
uint8[] dispatched_vehicles  # a fleet: the vehicle of each dispatched id (empty: one AGV)

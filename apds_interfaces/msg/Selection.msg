# The package the scheduling service chose to be delivered next.
# Published by the active SS node (FCFS or EDF) on /apds/selected, only when the DS has said
# the AGV is available (non-preemptive scheduling); consumed by the delivery service.

string ALGORITHM_FCFS = "FCFS"
string ALGORITHM_EDF = "EDF"

PackageRequest package  # the selected package, arrival_time stamped by the SS
string algorithm        # ALGORITHM_FCFS or ALGORITHM_EDF: the policy that chose it
uint32 pending          # packages still waiting in the SS queue after this selection
float64 time            # seconds of simulation time of the selection
uint8 vehicle           # a fleet's vehicle it is for (1..N); 0 = the one AGV (vehicle 1)

# The judge's record of a run: everything the simulator recorded (docs/simulator.md,
# "Results"), the very text of its results file. Published by the ECS simulator on
# /ecs/results when the run ends, and when it is stopped before (reason "stopped"); latched,
# so that a recorder or a report that comes late still gets it. A bag of the run holds it, and
# `./apds report BAG` rebuilds the report from it (docs/recording.md).

float64 time            # seconds of simulation time when the record was closed
string reason           # why the run ended: the scenario's end, "lost", "stopped", ...
string results_json     # the record as results_json writes it (sorted keys, rounded floats)

# What the delivery service tells the AGV state machine to do.
# Published by the delivery service on /apds/cmd (latched: the command holds until the next);
# consumed by the AGV node, which turns it into the start/stop inputs of its state machine.

uint8 ACTION_STOP = 0          # stop where it is
uint8 ACTION_START = 1         # drive along the track in the AGV's current heading
uint8 ACTION_TURN_AROUND = 2   # turn in place by pi, then drive on (the other way round)

uint8 DIRECTION_ANY = 0        # keep the current travel direction
uint8 DIRECTION_CW = 1         # clockwise on screen
uint8 DIRECTION_CCW = 2        # counter-clockwise on screen

uint8 action
uint8 direction      # DIRECTION_*: the way round the track the DS chose for this leg
float64 target_x     # the leg's goal, feet (house or pickup station)
float64 target_y     # feet
uint32 package_id    # the package carried on this leg, PackageRequest.ID_UNASSIGNED if none
uint32 seq           # increments with every new command, so a repeat is recognisable
float64 time         # seconds of simulation time of the command

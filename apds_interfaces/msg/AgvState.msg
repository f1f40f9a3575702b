# The AGV state machine's current state and outputs, for watchers (progress, plots, tests).
# Published by the AGV node on /apds/agv/state whenever the machine changes state.

string STATE_STOP = "stop"
string STATE_STRAIGHT = "straight"
string STATE_LEFT = "left"
string STATE_RIGHT = "right"
string STATE_TURN_AROUND = "turn_around"

string state
float64 x_velocity         # feet per second, the command just sent
float64 y_velocity         # feet per second
float64 angular_velocity   # radians per second
float64 displacement       # feet, the e(t) the reaction saw
float64 time               # seconds of simulation time of the reaction

# Step k of a lockstep run: "the world is at time t; react once".
# Published by the ECS simulator on /ecs/tick after it has published step k's sensor data.
# A participant reacts once it has received, on each topic it subscribes to, the count of
# messages listed here, then answers with a LockstepAck. The counts go by position in a
# numbered topic list (a layout) so that the names, the costly part to deserialise, travel
# only when the list changes or a member lacks it (docs/lockstep.md).

uint64 step
float64 time             # seconds of simulation time at this step
uint32 layout            # the number of the topic list `counts` follows (from 1)
string[] topics          # that list, when this tick announces it; empty otherwise
uint64[] counts          # cumulative messages published on the layout's topics, all publishers
string[] joined          # nodes whose KIND_JOIN this tick answers: the first step waited for them

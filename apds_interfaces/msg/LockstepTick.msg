# Step k of a lockstep run: "the world is at time t; react once".
# Published by the ECS simulator on /ecs/tick after it has published step k's sensor data.
# A participant reacts once it has received, on each topic it subscribes to, the count of
# messages listed here, then answers with a LockstepAck. Counts travel as two parallel
# arrays (topics[i] has counts[i]) because nested messages cost ~10x more to deserialize.

uint64 step
float64 time             # seconds of simulation time at this step
string[] topics          # every topic a lockstep publisher has published on
uint64[] counts          # cumulative messages published on topics[i], all publishers

# Step k of a lockstep run: "the world is at time t; react once".
# Published by the ECS simulator on /ecs/tick after it has published step k's sensor data.
# A participant reacts once it has received, on each topic it subscribes to, at least the
# count of messages listed here, then answers with a LockstepAck.

uint64 step
float64 time             # seconds of simulation time at this step
TopicCount[] published   # cumulative counts per topic, from every lockstep publisher

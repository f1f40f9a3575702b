# How many messages have been published on one topic since the run started.
# Carried by LockstepTick and LockstepAck so that a receiver can wait for every message
# published before a step boundary (the lockstep causal barrier, docs/lockstep.md).

string topic
uint64 count

# A lockstep participant's answer: joined, done with a step, or leaving.
# Published by every node taking part in lockstep (AGV, SS, DS, lifecycle manager) on
# /ecs/ack; the ECS simulator does not start step k+1 before every joined node acked step k.

uint8 KIND_JOIN = 0      # start waiting for me from the next step on
uint8 KIND_DONE = 1      # I have reacted to `step` and published everything it caused
uint8 KIND_LEAVE = 2     # stop waiting for me

uint8 kind
string node                # fully qualified node name
uint64 step
string[] topics            # the topics I publish on
uint64[] counts            # my cumulative messages on topics[i]
string[] subscribed        # with KIND_JOIN: the gated topics I consume (for the start-up match check)

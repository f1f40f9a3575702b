# A lockstep participant's answer: joined, done with a step, or leaving.
# Published by every node taking part in lockstep (AGV, SS, DS, lifecycle manager) on
# /ecs/ack; the ECS simulator does not start step k+1 before every joined node acked step k
# (an idle one: only in a step that brings it input).
# Counts go by position in the sender's own topic list, sent with KIND_JOIN and again
# whenever it grows (one writer, reliable: the simulator holds every list in order).

uint8 KIND_JOIN = 0      # start waiting for me from the next step on
uint8 KIND_DONE = 1      # I have reacted to `step` and published everything it caused
uint8 KIND_LEAVE = 2     # stop waiting for me
uint8 KIND_WAKE = 3      # no longer idle: wait for me from the next step on (not an ack of a step)

uint8 kind
string node                # fully qualified node name
uint64 step
bool idle                  # with KIND_DONE: until a step brings me input I publish nothing and
                           # hold nothing, so wait for me only in steps that bring me input
uint32 layout              # the tick layout I hold (0: none): an older one is announced again
string[] topics            # the topics I publish on, in the order of counts; empty: unchanged
uint64[] counts            # my cumulative messages on each of my topics, by position
string[] subscribed        # with KIND_JOIN: the gated topics I consume (for the start-up match check)

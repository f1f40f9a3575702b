name: interactive
description: >-
  The course simulator: an empty queue that fills from Add to Q and /addRequest, and a clock
  that does not end (the default of ./apds sim).
algorithm: FCFS
end:
  all_delivered: false
  max_time: 1000000     # the scenario format's longest: 11.5 days
requests: []

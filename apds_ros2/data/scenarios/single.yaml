# Test cases 2 and 3: one package, to house 1, requested as the run starts.
name: single
description: One package to house 1 at t = 0.
algorithm: FCFS
end:
  all_delivered: true
  max_time: 600
requests:
  - {at: 0, delivery_time: 2, house: 1, deadline: 200}

# One package to each house, in house order, a second apart (test case 4 in small).
name: one_per_house
description: Houses 1, 2, 3 at t = 1, 2, 3.
algorithm: FCFS
end:
  all_delivered: true
  max_time: 1000
requests:
  - {at: 1, delivery_time: 1, house: 1, deadline: 300}
  - {at: 2, delivery_time: 1, house: 2, deadline: 150}
  - {at: 3, delivery_time: 1, house: 3, deadline: 100}

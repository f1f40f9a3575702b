# Test case 3 (./apds grade): one package delivered, back to the pickup station, a second one
# delivered. The second arrives while the first is out, so it waits for the AGV's return.
name: two_in_turn
description: Two packages, to houses 2 and 3, the second arriving while the first is out.
algorithm: FCFS
end:
  all_delivered: true
  max_time: 900
requests:
  - {at: 0, delivery_time: 2, house: 2, deadline: 300}
  - {at: 5, delivery_time: 1, house: 3, deadline: 600}

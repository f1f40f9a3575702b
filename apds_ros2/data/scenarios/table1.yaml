# The spec's Table 1: the graded workload of test cases 4 (FCFS) and 5 (EDF).
# Arrival times become `at`; deadlines are absolute simulation seconds. The simulator's
# `algorithm` parameter (or a switch below) picks FCFS or EDF for a run.
name: table1
description: Spec Table 1, eight packages arriving between 2 s and 22 s.
algorithm: FCFS
end:
  all_delivered: true
  max_time: 2000
requests:
  - {at: 2, delivery_time: 3, house: 3, deadline: 140}
  - {at: 3, delivery_time: 5, house: 2, deadline: 1005}
  - {at: 6, delivery_time: 1, house: 2, deadline: 250}
  - {at: 11, delivery_time: 6, house: 1, deadline: 700}
  - {at: 12, delivery_time: 2, house: 3, deadline: 900}
  - {at: 13, delivery_time: 1, house: 3, deadline: 1500}
  - {at: 20, delivery_time: 1, house: 2, deadline: 1500}
  - {at: 22, delivery_time: 2, house: 1, deadline: 5000}

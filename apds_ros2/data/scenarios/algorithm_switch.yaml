# Starts under FCFS and switches to EDF while packages are waiting: the APDS must hand its
# queue from one scheduler to the other without losing or repeating a package.
name: algorithm_switch
description: Four packages; FCFS until 30 s, then EDF.
algorithm: FCFS
end:
  all_delivered: true
  max_time: 1500
requests:
  - {at: 1, delivery_time: 1, house: 1, deadline: 900}
  - {at: 2, delivery_time: 2, house: 3, deadline: 600}
  - {at: 3, delivery_time: 1, house: 2, deadline: 300}
  - {at: 4, delivery_time: 3, house: 3, deadline: 200}
switches:
  - {at: 30, algorithm: EDF}

# No packages: the vehicle only drives (test case 1), for 60 simulation seconds.
# Also the realtime benchmark's scenario (bench/bench_realtime_factor.py).
name: drive_60s
description: 60 s of driving, no requests.
algorithm: FCFS
end:
  all_delivered: false
  max_time: 60

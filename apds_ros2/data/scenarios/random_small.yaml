# Six seeded random requests (the Add to Q generator), one every 15 s from t = 1.
name: random_small
description: Six random packages, seed 7.
algorithm: EDF
end:
  all_delivered: true
  max_time: 1500
random: {count: 6, seed: 7, start: 1, period: 15}

# The cheapest show that flies: two drones take off to 0.8 m and land (4.5 s), for the tests of
# what fly and simulate conclude from a whole flight (verdicts, exit codes), not of how it is flown.
show: pair_2
music: {bpm: 120, beats_per_bar: 4, offset: 0.5s}
stage:
  geofence: {min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
  safety_model: velocity
  a_max: 1.0                    # as hop_5 and the sample shows
fleet:
  platform: bebop2
  names: [ana, ben]
  home: {line: {start: [-1, -3, 0], end: [1, -3, 0]}}
  heading: 90
sequence:
  - takeoff: {height: 0.8, duration: 1 bars}
  - land: {duration: 1 bars}

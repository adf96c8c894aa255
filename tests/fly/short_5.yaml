# A shortened intro_5 for the fly tests: take off, a ring, back home, land (about 13 s).
show: short_5
music: {bpm: 120, beats_per_bar: 4, offset: 0.5s}
stage:
  geofence: {min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
  safety_model: velocity
  tracking_bound: 1.0           # m: dan is held back by ben's rows on the way to the ring (0.63-0.77 m worst)
  a_max: 1.0                    # as the sample shows (at the paper's 0.2 the rows throttle drones passing 1.5 m apart: 2.8 m worst tracking)
fleet:
  platform: bebop2
  names: [ana, ben, cleo, dan, eva]
  home: {line: {start: [-4, -3, 0], end: [4, -3, 0]}}
  heading: 90
formations:
  ring: {circle: {center: [0, 0, 1.5], radius: 2.5}}
sequence:
  - takeoff: {height: 1.2, duration: 2 bars}
  - goto: {formation: ring, duration: 3 bars}
  - goto: {formation: home, duration: 2 bars, yaw: 90}
  - land: {duration: 2 bars}

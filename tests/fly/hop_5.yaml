# The shortest useful show for the distributed tests: five drones take off, hover a bar, land (~10 s).
show: hop_5
music: {bpm: 120, beats_per_bar: 4, offset: 0.5s}
stage:
  geofence: {min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}
  min_separation: 0.8
  inflation: 0.3
  safety_model: velocity
  a_max: 1.0                    # as the sample shows (at the paper's 0.2 the rows throttle drones passing 1.5 m apart: 2.8 m worst tracking)
fleet:
  platform: bebop2
  names: [ana, ben, cleo, dan, eva]
  home: {line: {start: [-4, -3, 0], end: [4, -3, 0]}}
  heading: 90
sequence:
  - takeoff: {height: 1.2, duration: 2 bars}
  - hold: 1 bars
  - land: {duration: 2 bars}

# yaml-language-server: $schema=../showctl/data/show.schema.json
# Fifty drones through a ring, a helix and a wall, with groups moving differently at once.
# Every formation is spaced >= 1.5 m (d_safe = 1.1 m). The formation sequence is a palindrome
# (homes -> ring -> helix -> wall -> helix -> ring -> homes): optimal assignments undo each other,
# so each drone returns above its own home on straight, non-crossing paths.
show: formations_50
description: 50-drone formation show - ring, orbit, helix, wall, waves, groups.
music: {bpm: 96, beats_per_bar: 4, offset: 0s}       # one bar = 2.5 s
stage:
  geofence: {min: [-20, -20, 0], max: [20, 20, 14], margin: 1.0}
  min_separation: 0.8
  inflation: 0.3
  safety_model: velocity
  a_max: 1.0                    # m/s² of braking the safe-distance rows count on: 30 % of the
                                # bebop2's tilt-limited 3.4 (at the paper's 0.2 the rows throttled drones passing 1.5 m
                                # apart: tracking 1.4 m RMS, 6.2 m max; at 1.0: 0.04 m RMS, 0.22 m max)
fleet:
  platform: bebop2
  count: 50
  home: {grid: {rows: 5, cols: 10, spacing: 2.5}}       # 22.5 m x 10 m carpet on the ground
groups:
  even: {start: 0, step: 2}
  odd: {start: 1, step: 2}
formations:
  ring: {circle: {radius: 12}, center: [0, 0, 4]}                      # 1.51 m apart
  helix: {helix: {radius: 8, turns: 3, height: 6}, center: [0, 0, 3]}  # 3.1 m apart, turns 2 m apart
  wall: {grid: {rows: 5, cols: 10, spacing: 2.5, plane: xz}, center: [0, 2, 7]}
sequence:
  - takeoff: {height: 2, duration: 2 bars}
  - goto: {formation: ring, duration: 4 bars, yaw: face_center}
  - orbit: {formation: ring, turns: 1, duration: 12 bars, yaw: face_center}
  - parallel:                                   # neighbours on the ring do different things
      - group: even
        do:
          - wave: {amplitude: 0.6, period: 2 bars, duration: 4 bars, direction: [0, 0, 1], phase_step: 45}
      - group: odd
        do:
          - path: {waypoints: [[0, 0, -1.0], [0, 0, 0.8], [0, 0, 0]], relative: true, duration: 4 bars}
  - goto: {formation: helix, duration: 4 bars}
  - rotate: {formation: helix, turns: -1, duration: 10 bars, yaw: face_travel}
  - goto: {formation: wall, duration: 4 bars, yaw: -90}
  - wave: {amplitude: 0.8, period: 4 bars, duration: 8 bars, direction: [0, 1, 0], phase_by: x, phase_step: 36}
  - repeat:
      times: 2
      do:
        - hold: 2 beats
        - wave: {amplitude: 0.4, period: 2 bars, duration: 2 bars, ramp: 1 bar, group: even}
  - goto: {formation: helix, duration: 5 bars}
  - goto: {formation: ring, duration: 5 bars}
  - goto: {formation: home, height: 2, duration: 4 bars, yaw: 0}
  - land: {duration: 2 bars}

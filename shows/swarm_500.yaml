# yaml-language-server: $schema=../showctl/data/show.schema.json
# Five hundred drones: a rotated carpet with a travelling wave, a flat spiral that turns once,
# a helix, and back. Spacing >= 2 m everywhere (d_safe = 1.1 m). The formation sequence is a
# palindrome (homes -> carpet -> spiral -> helix -> spiral -> carpet -> homes), so the optimal
# assignments undo each other and each drone lands on its own home without crossing paths.
show: swarm_500
description: 500-drone outdoor-scale formation show (compile-time benchmark).
stage:
  geofence: {min: [-45, -45, 0], max: [45, 45, 30], margin: 2.0}
  min_separation: 0.8
  inflation: 0.3
  safety_model: velocity
  a_max: 1.0                    # m/s² of braking the safe-distance rows count on: 30 % of the
                                # bebop2's tilt-limited 3.4 (the paper used 0.2, which throttles drones
                                # passing within a few metres of each other)
fleet:
  platform: bebop2
  count: 500
  home: {grid: {rows: 20, cols: 25, spacing: 2.5}}             # 60 m x 47.5 m on the ground
formations:
  carpet: {grid: {rows: 20, cols: 25, spacing: 2.5}, center: [0, 0, 6], rotation: 30}
  spiral: {spiral: {radius: 4, radius_end: 36, turns: 8}, center: [0, 0, 8]}     # 4 m between turns
  helix: {helix: {radius: 33, turns: 6, height: 12, start_angle: 10}, center: [0, 0, 6]}   # 2 m between turns
sequence:
  - takeoff: {height: 3, duration: 8s}
  - goto: {formation: carpet, duration: 16s}
  - wave: {amplitude: 1.0, period: 8s, duration: 24s, direction: [0, 0, 1], phase_by: x, phase_step: 15}
  - goto: {formation: spiral, duration: 20s}
  - orbit: {formation: spiral, turns: 1, duration: 90s, yaw: face_travel}
  - goto: {formation: helix, duration: 20s}
  - hold: 4s
  - goto: {formation: spiral, duration: 24s}
  - goto: {formation: carpet, duration: 20s}
  - goto: {formation: home, height: 3, duration: 16s}
  - land: {duration: 8s}

# yaml-language-server: $schema=../showctl/data/show.schema.json
# The paper's geofence experiment (Fig. 8, Sec. V-D): one drone flies at 3 m/s towards a goal
# 1 m beyond the controller's (inner) fence plane; the hard outer fence lies 0.5 m further out.
# Outer fence x_max = 4.5 m, margin 1.5 m -> inner plane x = 3.0 m, goal x = 4.0 m.
# Leaving the inner fence is on purpose: validate reports it as a finding, the compiler warns.
show: paper_fig8_geofence
description: Fig. 8 of Dancing UAVs (ICUAS 2017) - flying at a geofence plane at 3 m/s.
stage:
  geofence: {min: [-5.5, -3, 0], max: [4.5, 3, 4.5], margin: 1.5}
  min_separation: 1.5
  inflation: 0.5
  safety_model: velocity
  a_max: 0.2
  peer_model: static            # the paper's controller: only positions are shared
  sidestep: false
  braking_lag: false           # the paper's bound on the command alone
  avoidance: none               # no time-horizon avoidance rows
fleet:
  platform: bebop2
  names: [uav1]
  home: [[-3.5, 0, 0]]
formations:
  goal: {points: [[4.0, 0, 2.0]]}     # 1 m beyond the inner plane x = 3.0
sequence:
  - takeoff: {height: 2.0, duration: 5s}
  - hold: 2s
  # Timed by speed: 7.5 m at 3 m/s with smooth ramps (2.25 s at 2 m/s²): 4.75 s.
  - goto: {formation: goal, speed: 3.0, accel: 2.0, yaw: face_travel}
  - hold: 4s
  - goto: {formation: home, duration: 7s}
  - land: {duration: 5s}

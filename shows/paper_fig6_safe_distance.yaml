# yaml-language-server: $schema=../showctl/data/show.schema.json
# The paper's safe-distance experiment (Fig. 6, Sec. V-C): two drones start 5 m apart and fly to
# the same goal in the x-y plane at 2 m/s (the paper flew 1, 2 and 3 m/s; change `speed`), at
# heights 1.25 m and 1.75 m so that a software fault cannot make them collide. The controller's
# safe distance is 2 m (min_separation 1.5 + inflation 0.5) with the velocity-level model and
# a_max = 0.2 m/s². The trajectories themselves meet: keeping the drones 2 m apart is the LP's job,
# so compiling warns that the goal is closer than d_safe.
show: paper_fig6_safe_distance
description: Fig. 6 of Dancing UAVs (ICUAS 2017) - two drones, same goal, d_safe 2 m.
stage:
  geofence: {min: [-5, -3, 0], max: [5, 3, 3], margin: 0.5}
  min_separation: 1.5
  inflation: 0.5                # d_safe = 2 m, the paper's safe distance
  safety_model: velocity
  a_max: 0.2
  peer_model: static            # the paper's controller: only positions are shared
  sidestep: false
  braking_lag: false           # the paper's bound on the command alone
  avoidance: none               # no time-horizon avoidance rows
fleet:
  platform: bebop2
  names: [uav1, uav2]
  home: [[-2.5, 0, 0], [2.5, 0, 0]]   # 5 m apart
formations:
  start: {points: [[-2.5, 0, 1.25], [2.5, 0, 1.75]]}
  goal: {points: [[0, 0, 1.25], [0, 0, 1.75]]}
sequence:
  - takeoff: {height: 1.25, duration: 4s}
  - goto: {formation: start, keep_order: true, duration: 3s}      # uav2 climbs to 1.75 m
  - hold: 2s
  # Timed by speed: cruise 2 m/s, smooth ramps at the platform's 2.5 m/s² (ramp 1.2 s).
  - goto: {formation: goal, keep_order: true, speed: 2.0}
  - hold: 5s
  - goto: {formation: home, duration: 4s}                         # back above the homes
  - land: {duration: 5s}

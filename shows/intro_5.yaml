# yaml-language-server: $schema=../showctl/data/show.schema.json
# Five-drone introduction of a dance show, timed to the music (120 BPM, 4/4, first beat at 0.5 s).
# Formations are spaced >= 2 m (d_safe = 0.8 + 0.3 = 1.1 m). The formation sequence is a
# palindrome (homes -> ring -> wall -> ring -> homes), so the optimal assignments undo each other
# and every drone comes back above its own home on a straight, non-crossing path.
show: intro_5
description: Dance-show introduction with five drones (after Dancing UAVs, ICUAS 2017).
music: {bpm: 120, beats_per_bar: 4, offset: 0.5s}
stage:
  geofence: {min: [-6, -5, 0], max: [6, 5, 4], margin: 0.5}
  min_separation: 0.8           # hard limit, judged
  inflation: 0.3                # the controller aims at d_safe = 1.1 m
  safety_model: velocity
  tracking_bound: 0.5           # m: a flight tracking worse is not "flown" (simulate: 0.03-0.06 m
                                # RMS, 0.40 m worst, where the rows slow cleo past dan)
  a_max: 1.0                    # m/s² of braking the safe-distance rows count on: 30 % of the
                                # bebop2's tilt-limited 3.4 (at the paper's 0.2 the rows throttled
                                # drones passing 1.5 m apart: tracking 0.4-0.6 m RMS, 2.4 m max;
                                # at 1.0: 0.02-0.06 m RMS, 0.4 m max)
fleet:
  platform: bebop2
  names: [ana, ben, cleo, dan, eva]
  home: {line: {start: [-4, -3, 0], end: [4, -3, 0]}}      # 2 m apart
  heading: 90                   # facing upstage (+y) on the ground
groups:
  wings: [ana, eva]
  centre: [ben, cleo, dan]
formations:
  ring: {circle: {center: [0, 0, 1.8], radius: 2.5}}        # 2.9 m apart
  wall: {line: {start: [-4, 0, 2.2], end: [4, 0, 2.2]}}     # 2 m apart
cues:
  chorus: bar 18
sequence:
  - takeoff: {height: 1.2, duration: 2 bars}
  - goto: {formation: ring, duration: 4 bars, yaw: face_center}
  - orbit: {formation: ring, turns: 1, duration: 8 bars, yaw: face_center}
  - goto: {formation: wall, duration: 2 bars, yaw: -90}     # face the audience (-y)
  - at: chorus
    parallel:
      - group: wings
        do:
          - wave: {amplitude: 0.3, period: 2 bars, duration: 4 bars, direction: [0, 0, 1]}
      - group: centre
        do:
          - wave: {amplitude: 0.4, period: 2 bars, duration: 4 bars, direction: [0, 1, 0], phase_step: 90}
  - hold: 4 beats
  - goto: {formation: ring, duration: 2 bars, yaw: 90}
  - goto: {formation: home, duration: 3 bars, yaw: 90}     # back above the homes, same height
  - land: {duration: 3 bars}

# A general 7-axis arm without a mechanical remote centre of motion, holding the 30-degree
# laparoscope of Section V: the Franka Emika Panda (Section VI and beyond, issue 7, item 4).
# The port is kept by the task's `rcm` constraint (a virtual RCM): see tasks/rcm-*.yaml.
#
# Kinematics: the manufacturer's modified (Craig) Denavit-Hartenberg parameters, one link
# T_i = R(x, alpha_{i-1}) T(x, a_{i-1}) R(z, theta_i) T(z, d_i), and the joint limits, from
# Franka Control Interface documentation, "Robot and interface specifications",
# https://frankaemika.github.io/docs/control_parameters.html (metres there, mm here):
#   i   a_{i-1}   d_i     alpha_{i-1}   limits (rad)
#   1   0         333     0             [-2.8973, 2.8973]
#   2   0         0       -pi/2         [-1.7628, 1.7628]
#   3   0         316     pi/2          [-2.8973, 2.8973]
#   4   82.5      0       pi/2          [-3.0718, -0.0698]
#   5   -82.5     384     -pi/2         [-2.8973, 2.8973]
#   6   0         0       pi/2          [-0.0175, 3.7525]
#   7   88        0       pi/2          [-2.8973, 2.8973]
#   flange        107     0
# Home is Franka's "ready" pose; there the flange points straight down at (306.9, 0, 590.3) mm
# from the Panda's own base. The laparoscope (ccmc's choice of mount): its shaft along the
# flange z-axis, tip 350 mm from the flange, camera calibration as eq. (24) with that length,
# gaze as eq. (25). Base coordinates (ccmc's setup, as for plrcm's RCM point and the other
# robots): z up, origin at the port, where the shaft crosses the body wall at home, 200 mm from
# the flange (150 mm of the scope inside the patient); the Panda's base is placed accordingly.
name: panda-laparoscope
description: >
  Franka Emika Panda (7 revolute axes, manufacturer's modified DH parameters) holding a
  30-degree laparoscope through a port; no mechanical RCM.

constants:
  camera_offset: -350 mm    # flange to scope tip: 350 mm along the shaft (tool -z)
  camera_tilt: 150 deg      # 30-degree angle of view, as eq. (24)
  gaze_distance: 30 mm      # eq. (25)
  mount_x: -306.890567 mm   # the Panda's base in base coordinates (origin at the port)
  mount_z: -390.282052 mm

joints:
  q1: {lower: -2.8973, upper: 2.8973, home: 0}
  q2: {lower: -1.7628, upper: 1.7628, home: -pi/4}
  q3: {lower: -2.8973, upper: 2.8973, home: 0}
  q4: {lower: -3.0718, upper: -0.0698, home: -3 pi/4}
  q5: {lower: -2.8973, upper: 2.8973, home: 0}
  q6: {lower: -0.0175, upper: 3.7525, home: pi/2}
  q7: {lower: -2.8973, upper: 2.8973, home: pi/4}

chain:
  - tx: mount_x       # the Panda's base, seen from the port
  - tz: mount_z
  - rz: q1            # link 1: alpha0 = 0, a0 = 0, d1 = 333 mm
  - tz: 333
  - rx: -pi/2         # link 2: alpha1 = -pi/2
  - rz: q2
  - rx: pi/2          # link 3: alpha2 = pi/2, d3 = 316 mm
  - rz: q3
  - tz: 316
  - rx: pi/2          # link 4: alpha3 = pi/2, a3 = 82.5 mm
  - tx: 82.5
  - rz: q4
  - rx: -pi/2         # link 5: alpha4 = -pi/2, a4 = -82.5 mm, d5 = 384 mm
  - tx: -82.5
  - rz: q5
  - tz: 384
  - rx: pi/2          # link 6: alpha5 = pi/2
  - rz: q6
  - rx: pi/2          # link 7: alpha6 = pi/2, a6 = 88 mm
  - tx: 88
  - rz: q7
  - tz: 107           # flange: d = 107 mm

frames:
  flange: {after: end, description: "the Panda's flange: z out of the flange"}
  tool:
    after: end
    offset: [{rx: 180 deg}]
    description: "instrument frame {e}: z along the shaft, pointing out of the patient (as plrcm's tool)"
  camera:
    after: end
    offset: [{rx: 180 deg}, {tz: camera_offset}, {rx: camera_tilt}]
    description: "camera frame {c} at the scope tip: z along the view direction"
  gaze:
    after: end
    offset: [{rx: 180 deg}, {tz: camera_offset}, {rx: camera_tilt}, {tz: gaze_distance}, {ry: 180 deg}]
    description: "gaze frame {g}: z points from the gaze centre back to the camera"
  elbow: {after: q4, description: "the Panda's elbow: on the axis of joint 4 (for safety envelopes)"}
  port: {after: base, description: "the port in the body wall: the origin"}
  panda-base: {after: base, offset: [{tx: mount_x}, {tz: mount_z}], description: "the Panda's own base frame"}

# Named parts of the mechanism, for a task's keep-in / keep-out constraints (docs/envelopes.md).
geometry:
  forearm: {frame: elbow, segment: [[0, 0, 0], [-82.5, 384, 0]], radius: 60 mm, description: "elbow to wrist, a capsule"}

# A 7-axis robot with a 2-DOF passive wrist, in the spirit of the paper's HISAR (Section VI,
# Fig. 5b: "frame-suspended passive-wrist surgical robot"; its kinematic parameters are not
# published, so these are ccmc's choice). Five active axes carry a gimbal whose two passive
# axes let the instrument comply with the port of entry: a Cartesian stage (d1 d2 d3), a yaw
# (theta4) and the pitch of a 120 mm link (theta5), then the passive gimbal (theta6 about x,
# theta7 about y) holding the 30-degree laparoscope of Section V with its shaft through the
# gimbal centre.
#
# The controller commands only d1..theta5. theta6 and theta7 are unknowns of each step's QP,
# tied to the active joints by the task's `rcm` (fulcrum) constraint; their dq is the predicted
# passive motion (docs/section6.md). Tasks on this robot must have an rcm constraint: see
# tasks/rcm-*.yaml. Base coordinates: z up; the port is at the origin, 150 mm below the gimbal
# centre at home (all joints 0), where the shaft is vertical.
name: passive-wrist
description: >
  HISAR-like 7-axis robot: XYZ stage, yaw, pitch link, and a 2-DOF passive gimbal holding a
  30-degree laparoscope through a port.

constants:
  column: 270 mm            # height of the yaw/pitch head above the origin at d3 = 0
  link: -120 mm             # pitch axis to gimbal centre
  camera_offset: -300 mm    # gimbal centre to scope tip, along the shaft (tool -z)
  camera_tilt: 150 deg      # 30-degree angle of view, as eq. (24)
  gaze_distance: 30 mm      # eq. (25)

joints:
  d1: {lower: -200, upper: 200}
  d2: {lower: -200, upper: 200}
  d3: {lower: -100, upper: 100}
  theta4: {lower: -pi, upper: pi}
  theta5: {lower: -1, upper: 1}
  theta6: {lower: -1.2, upper: 1.2, passive: true}
  theta7: {lower: -1.2, upper: 1.2, passive: true}

chain:
  - tx: d1
  - ty: d2
  - tz: d3
  - tz: column
  - rz: theta4
  - ry: theta5
  - tz: link
  - rx: theta6
  - ry: theta7

frames:
  tool: {after: end, description: "instrument frame {e} at the gimbal centre: z along the shaft, out of the patient"}
  camera:
    after: end
    offset: [{tz: camera_offset}, {rx: camera_tilt}]
    description: "camera frame {c} at the scope tip: z along the view direction"
  gaze:
    after: end
    offset: [{tz: camera_offset}, {rx: camera_tilt}, {tz: gaze_distance}, {ry: 180 deg}]
    description: "gaze frame {g}: z points from the gaze centre back to the camera"
  port: {after: base, description: "the port of entry in the body wall (base-fixed)"}

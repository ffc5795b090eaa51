# The 8-axis Parallel-Linkage Remote-Center-of-Motion robot (PLRCM) of Funda, Taylor et al.,
# IEEE T-RA 1996, Section V-A, eq. (23)-(25), holding a 30-degree laparoscope.
# Units: mm and rad; degrees only where written with 'deg'.
name: plrcm
description: >
  3-axis XYZ stage (d1 d2 d3), parallel four-bar RCM linkage (theta4 theta5), instrument
  carrier (d6 theta7) and camera rotation stage (theta8). The paper gives no joint limits;
  these are ccmc's choice.

constants:
  rcm_tilt: -31 deg            # R(x, -alpha), alpha = 31 deg, eq. (23)
  camera_offset: -165.464 mm   # eTc = T(z, -165.464 mm) R(x, 150 deg), eq. (24)
  camera_tilt: 150 deg         # 30-degree angle of view
  gaze_distance: 30 mm         # eq. (25)

joints:
  d1: {lower: -100, upper: 100}
  d2: {lower: -100, upper: 100}
  d3: {lower: -100, upper: 100}
  theta4: {lower: -1.2, upper: 1.2}
  theta5: {lower: -1.2, upper: 1.2}
  d6: {lower: -100, upper: 100}
  theta7: {lower: -pi, upper: pi}
  theta8: {lower: -pi, upper: pi}

chain:                          # bTe ... eTc R(z, theta8), eq. (23)
  - tx: d1
  - ty: d2
  - tz: d3
  - rx: theta4
  - ry: theta5
  - rx: rcm_tilt
  - tz: d6
  - rz: theta7
  - tz: camera_offset
  - rx: camera_tilt
  - rz: theta8

frames:
  tool: {after: theta7, description: "end effector {e}, the laparoscope tip"}
  camera: {after: theta8, description: "camera frame {c}: z along the view direction"}
  gaze:
    after: theta8
    offset: [{tz: gaze_distance}, {ry: 180 deg}]   # cTg = T(z, 30 mm) R(y, 180 deg), eq. (25)
    description: "gaze frame {g}: z points from the gaze centre back to the camera"

# rotate-view-upright: rotate-view (Table I) with the upright camera of Section VI. In the in vivo
# trials the surgeons asked that the camera stay "upright" in every camera motion mode; the
# paper added the projected angle between the "upright" direction and the gaze-frame y-axis
# to the gaze objective. That angle is measured about the gaze z-axis, in the image plane;
# rotate-view turns the horizon on purpose, so here the angle follows the command
# (angle: command): it turns as commanded, and the step's other rotations do not turn it.
name: rotate-view-upright
description: Rotate the view about the gaze axis, keeping the gaze centre fixed. Camera kept upright (Section VI).
command: gaze

objectives:
  - frame: gaze                    # Table I {g} r,d o: ||W_g (d^g x - d^g x_d)||, w_g = [LLLHHH]
    target: command
    weights: [L, L, L, H, H, H]
  - frame: joints                  # Table I {j} r,d o: ||W_j dq||, w_j = [L ... L]
    weights: L
  - kind: upright                  # Section VI: projected angle of world up from the gaze y-axis
    frame: gaze
    up: [0, 0, 1]                  # base z is up (the laparoscope points down into the patient)
    angle: command
    weights: H

constraints:
  - kind: interval                 # Table I {g} r c: |(d^g x - d^g x_d)[1,2,3]| <= 0.01
    frame: gaze
    dofs: [x, y, z]
    bound: 0.01
    when: redundant
  - kind: interval                 # Table I {g} r c: |(d^g x - d^g x_d)[4,5,6]| <= 0.001 |d^g x_d|
    frame: gaze
    dofs: [rx, ry, rz]
    bound: {relative: 0.001}
    when: redundant
  - kind: joint-limits             # Table I {j} r,d c: q_lo - q <= dq <= q_hi - q

protocol:                          # Section V-B: 100 uniform steps from q = 0
  steps: 100
  command: [0, 0, 0, 0, 0, 0.01]   # 0.01 rad per step about gaze z

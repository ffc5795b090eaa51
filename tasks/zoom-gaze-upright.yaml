# zoom-gaze-upright: zoom-gaze (Table I) with the upright camera of Section VI. In the in vivo
# trials the surgeons asked that the camera stay "upright" in every camera motion mode; the
# paper added the projected angle between the "upright" direction and the gaze-frame y-axis
# to the gaze objective. That angle is measured about the gaze z-axis, in the image plane;
# angle: 0 holds the horizon level while zooming.
name: zoom-gaze-upright
description: Zoom along the view direction (camera z), keeping the gaze centre on the view axis. Camera kept upright (Section VI).
command: camera

objectives:
  - frame: camera                  # Table I {c} r,d o: ||W_c (d^c x - d^c x_d)||, w_c = [LLHLLH]
    target: command
    weights: [L, L, H, L, L, H]
  - frame: gaze                    # Table I {g} r,d o: ||W_g (d^g x + d^c x_d)||, w_g = [LLHLLH]
    target: carried
    weights: [L, L, H, L, L, H]
  - frame: joints                  # Table I {j} r,d o: ||W_j dq||, w_j = [L ... L]
    weights: L
  - kind: upright                  # Section VI: projected angle of world up from the gaze y-axis
    frame: gaze
    up: [0, 0, 1]                  # base z is up (the laparoscope points down into the patient)
    angle: 0
    weights: H

constraints:
  - kind: interval                 # Table I {g} r c: |(d^g x + d^c x_d)[1,2,3]| <= 0.001 |d^c x_d|
    frame: gaze
    target: carried
    dofs: [x, y, z]
    bound: {relative: 0.001}
    when: redundant
  - kind: interval                 # Table I {g} r c: |(d^g x + d^c x_d)[4,5,6]| <= 0.001
    frame: gaze
    target: carried
    dofs: [rx, ry, rz]
    bound: 0.001
    when: redundant
  - kind: joint-limits             # Table I {j} r,d c: q_lo - q <= dq <= q_hi - q

protocol:                          # Section V-B: 100 uniform steps from q = 0
  steps: 100
  command: [0, 0, 1, 0, 0, 0]      # 1 mm per step along the camera's view direction

# translate-gaze-upright: translate-gaze (Table I) with the upright camera of Section VI. In the in vivo
# trials the surgeons asked that the camera stay "upright" in every camera motion mode; the
# paper added the projected angle between the "upright" direction and the gaze-frame y-axis
# to the gaze objective. That angle is measured about the gaze z-axis, in the image plane;
# angle: 0 holds the horizon level while the gaze translates, and the hard bound keeps
# it within 1 deg of level after every step.
name: translate-gaze-upright
description: Translate the gaze centre in the plane through it, orthogonal to the view direction. Camera kept upright (Section VI).
command: gaze                      # dx_d is given in the gaze frame {g}

objectives:
  - frame: gaze                    # Table I {g} r,d o: ||W_g (d^g x - d^g x_d)||, w_g = [HHHLLH]
    target: command
    weights: [H, H, H, L, L, H]
  - frame: joints                  # Table I {j} r,d o: ||W_j dq||, w_j = [L ... L]
    weights: L
  - kind: upright                  # Section VI: projected angle of world up from the gaze y-axis
    frame: gaze
    up: [0, 0, 1]                  # base z is up (the laparoscope points down into the patient)
    angle: 0
    weights: H

constraints:
  - kind: interval                 # Table I {g} r c: |(d^g x - d^g x_d)[1,2]| <= 0.001 |d^g x_d|
    frame: gaze
    dofs: [x, y]
    bound: {relative: 0.001}
    when: redundant
  - kind: interval                 # Table I {g} r c: |(d^g x - d^g x_d)[4,5,6]| <= 0.001
    frame: gaze
    dofs: [rx, ry, rz]
    bound: 0.001
    when: redundant
  - kind: upright                  # ... and a hard bound on it after every step
    frame: gaze
    up: [0, 0, 1]
    bound: 1 deg
  - kind: joint-limits             # Table I {j} r,d c: q_lo - q <= dq <= q_hi - q
    when: always

protocol:                          # Section V-B: 100 uniform steps from q = 0
  steps: 100
  command: [1, 0, 0, 0, 0, 0]      # 1 mm per step along gaze x

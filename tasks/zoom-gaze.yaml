# zoom-gaze: zoom in and out along the current view direction.
# Table I of Funda, Taylor et al. (IEEE T-RA 1996), row group "zoom-gaze"; one entry per row.
# The command is given in the camera frame {c}. Gaze-frame terms use the command carried into
# {g} by eq. (14)-(15); for a pure zoom [0, 0, dz, 0, 0, 0] that is Table I's -d^c x_d
# (the z-axes of {c} and {g} are collinear and opposite), and it stays right when a command
# has other components (e.g. closed-loop corrections).
name: zoom-gaze
description: Zoom along the view direction (camera z), keeping the gaze centre on the view axis.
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

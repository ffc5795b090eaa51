# rotate-view: rotate the view about the z-axis of the current gaze frame.
# Table I of Funda, Taylor et al. (IEEE T-RA 1996), row group "rotate-gaze" (Section V-B
# calls the task rotate-view); one entry per row.
name: rotate-view
description: Rotate the view about the gaze axis, keeping the gaze centre fixed.
command: gaze

objectives:
  - frame: gaze                    # Table I {g} r,d o: ||W_g (d^g x - d^g x_d)||, w_g = [LLLHHH]
    target: command
    weights: [L, L, L, H, H, H]
  - frame: joints                  # Table I {j} r,d o: ||W_j dq||, w_j = [L ... L]
    weights: L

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

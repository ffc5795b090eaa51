# translate-gaze: translate the gaze centre in the plane orthogonal to the gaze direction.
# Table I of Funda, Taylor et al. (IEEE T-RA 1996), row group "translate-gaze"; one entry per row.
name: translate-gaze
description: Translate the gaze centre in the plane through it, orthogonal to the view direction.
command: gaze                      # dx_d is given in the gaze frame {g}

objectives:
  - frame: gaze                    # Table I {g} r,d o: ||W_g (d^g x - d^g x_d)||, w_g = [HHHLLH]
    target: command
    weights: [H, H, H, L, L, H]
  - frame: joints                  # Table I {j} r,d o: ||W_j dq||, w_j = [L ... L]
    weights: L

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
  - kind: joint-limits             # Table I {j} r,d c: q_lo - q <= dq <= q_hi - q
    when: always

protocol:                          # Section V-B: 100 uniform steps from q = 0
  steps: 100
  command: [1, 0, 0, 0, 0, 0]      # 1 mm per step along gaze x

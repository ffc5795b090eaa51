# aim-laser-polygon: eq. (4) variant of aim-laser (an 8-sided polygon instead of the exact norm), for QP-only backends.
# aim-laser: the worked example of Section IV-A (Fig. 1) of Funda, Taylor et al. (IEEE T-RA 1996).
# Move the gaze centre onto a target [x, y, z, 0, 0, 0] so that a laser bore-sighted with the
# laparoscope hits it within eps_g, without sweeping the laparoscope tip through tissue.
# Compiles to eq. (18)-(19): objectives in {g}, {e} (here: tool) and {j}; constraints in all three.
name: aim-laser-polygon
description: Aim a bore-sighted laser beam at a target (Section IV-A, Fig. 1).
command: gaze

objectives:
  - frame: gaze                    # eq. (6): ||W_g (d^g x - d^g x_d)||, rotation about the view axis weighted high
    target: command
    weights: [H, H, M, L, L, H]
  - frame: tool                    # eq. (9): ||W_e d^e x||, minimize extraneous motion of the instrument
    target: zero
    weights: L
  - frame: joints                  # eq. (13): ||W_j dq||
    weights: L

constraints:
  - kind: polygon                  # eq. (4): 8 half-planes approximating eq. (3), inside the circle
    sides: 8
    fit: inner
    name: beam
    frame: gaze
    dofs: [x, y]
    bound: 0.05 mm
  - kind: interval                 # eq. (7)-(8): motion envelope of the laparoscope tip, translation
    name: tip-envelope
    frame: tool
    target: zero
    dofs: [x, y, z]
    bound: 2 mm
  - kind: joint-limits             # eq. (10)-(12)

protocol:
  steps: 10
  command: [1, 0.5, 0, 0, 0, 0]    # 1.1 mm per step towards the target

# rcm-pivot-gaze: pivot-gaze (Table I) through a port in the body wall (issue 7, items 3-4).
# The instrument shaft (the z-axis of `tool`) must keep passing within 0.5 mm of the port point:
# a virtual remote centre of motion on an arm without one (robots/panda-laparoscope.yaml), or
# the fulcrum that determines a passive wrist's motion (robots/passive-wrist.yaml). Through a
# port the instrument keeps 4 DOF (pivot about the port, insertion, roll), so the view tasks are
# task-deficient, as on plrcm-distal: the file has Table I's "r,d" rows, not the "r"-only ones.
# The port is the origin of base coordinates, where every shipped robot file puts it (plrcm's
# RCM point at home, the ports of panda-laparoscope and passive-wrist); for another setup give
# its [x, y, z] or the name of a base-fixed frame, or move it per step (docs/section6.md).
name: rcm-pivot-gaze
description: pivot-gaze with the shaft held within 0.5 mm of the port (virtual RCM / fulcrum).
command: gaze

objectives:
  - frame: gaze                    # Table I {g} r,d o: w_g = [LLLHHH]
    target: command
    weights: [L, L, L, H, H, H]
  - frame: joints                  # Table I {j} r,d o
    weights: L
  - kind: rcm                      # the shaft pulled back to the port, so that the bound below is a
    name: to-port                  # safety limit it stays well inside rather than where it rides
    frame: tool                    # (docs/section6.md: the distance over the runs with and without)
    port: [0, 0, 0]
    weights: M

constraints:
  - kind: rcm                      # |lateral displacement of the shaft at the port| <= eps
    name: port
    frame: tool
    port: [0, 0, 0]                # base coordinates (mm)
    bound: 0.5 mm
    form: cone                     # exact second-order cone; `form: polygon` for QP backends
  - kind: joint-limits             # Table I {j} r,d c

protocol:                          # Section V-B
  steps: 100
  command: [0, 0, 0, 0.01, 0, 0]

# aim-laser-staged: the aim-laser task of Section IV-A (Fig. 1) as a staged task (Section IV-A-3:
# "a task broken up into a sequence of discrete stages, each of which requires a different
# weight assignment"). A coarse approach moves the gaze centre towards the target at 2 mm per
# step with loose beam and tip bounds; within 5 mm of it, a fine alignment takes over at
# 0.25 mm per step with the paper's tight bounds and roll about the view axis weighted up.
# Both stages share one compiled problem: switching sets weights and bounds only.
# Run it with ccmc.stages.StagedController (a plain Controller runs the base task, no stages).
name: aim-laser-staged
description: Aim a bore-sighted laser at a target, coarse approach then fine alignment.
command: gaze

objectives:
  - frame: gaze                    # eq. (6), rotation about the view axis weighted high
    target: command
    weights: [H, H, M, L, L, H]
  - frame: tool                    # eq. (9): minimize extraneous motion of the instrument
    target: zero
    weights: L
  - frame: joints                  # eq. (13)
    weights: L

constraints:
  - kind: norm                     # eq. (3): the beam within eps_g of the commanded path
    name: beam
    frame: gaze
    dofs: [x, y]
    bound: 0.05 mm
  - kind: interval                 # eq. (7)-(8): motion envelope of the laparoscope tip
    name: tip-envelope
    frame: tool
    target: zero
    dofs: [x, y, z]
    bound: 2 mm
  - kind: joint-limits             # eq. (10)-(12)

stages:
  - name: approach
    goal: {position: [15, -100, -150], speed: 2 mm}     # the target, base coordinates (mm)
    weights: {gaze: [H, H, M, L, L, L]}                 # roll about the view axis does not matter yet
    bounds: {beam: 1 mm, tip-envelope: 4 mm}
    until: {distance: 5 mm}
    steps: 50                                           # at most
  - name: align
    goal: {position: [15, -100, -150], speed: 0.25 mm}
    weights: {gaze: [H, H, H, L, L, H]}
    bounds: {beam: 0.05 mm, tip-envelope: 0.5 mm}
    until: {distance: 0.01 mm}
    steps: 100

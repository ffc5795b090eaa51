# yaml-language-server: $schema=../schemas/sweep.schema.json
# Section VI's "predictable tuning": rotate-view on the 5-axis (task-deficient) PLRCM turns the
# view short of the command with Table I's joint weight L = 0.1; lower joint weights let theta8
# do the rotating. The line shows the shortfall of the commanded rotation against the weight.
name: rotate-view-weights
description: >
  rotate-view on the 5-axis PLRCM (plrcm-distal), 100 steps of 0.01 rad about gaze z, with the
  joint-space objective's importance from 1e-4 to 1 (Table I: L = 0.1).
tasks: [../tasks/rotate-view.yaml]
robots: [../robots/plrcm-distal.yaml]
axes:
  - weight: joints
    log: {from: 0.0001, to: 1, count: 17}
plots:
  - kind: line
    x: weight.joints
    y: shortfall
    log: true
    log_y: true
    title: rotate-view on the 5-axis PLRCM, shortfall of the commanded rotation against the joint weight
worst: 2

# yaml-language-server: $schema=../schemas/sweep.schema.json
# Where pivot-gaze works: the Section V run (100 steps of 0.01 rad about gaze x) on the 8-axis
# PLRCM from starts that move the base axes d2 and d3 (the ones that stop it from home: d3 at its
# lower limit, d2 near its upper one); the map shows the fraction of the 100 steps that were ok.
name: pivot-gaze-workspace
description: >
  pivot-gaze on the 8-axis PLRCM from starting poses over the base axes d2 and d3 (mm): how many
  of the protocol's 100 steps run before the base reaches its joint limits.
tasks: [../tasks/pivot-gaze.yaml]
robots: [../robots/plrcm.yaml]
axes:
  - start: d2
    grid: {from: -90, to: 90, count: 13}
  - start: d3
    grid: {from: -90, to: 90, count: 13}
plots:
  - kind: map
    x: start.d2
    y: start.d3
    value: ok_fraction
    title: pivot-gaze on the PLRCM, fraction of the 100 steps ok, by start d2 and d3 (mm)
worst: 3

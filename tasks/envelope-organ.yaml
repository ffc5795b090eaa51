# envelope-organ: translate-gaze over an organ whose surface the laparoscope's tip must not touch.
# A safety motion envelope (docs/envelopes.md): the camera tip, as a 1 mm ball, is kept out of the
# organ (the solid under the surface tasks/meshes/organ.stl, made by examples/make_meshes.py)
# with a 2 mm margin. The command moves the gaze point along gaze x as in Section V; where the
# organ bulges above the tip's path the tip slides up over it: the motion along the surface is
# kept, the motion into it is not. Tracking is an objective here, not a hard constraint (Table I's
# accuracy intervals would make the bump infeasible: exact or nothing). Run on robots/plrcm.yaml.
name: envelope-organ
description: translate-gaze with the camera tip kept 2 mm above an organ's surface (a mesh).
command: gaze

geometry:
  tip: {frame: camera, point: [0, 0, 0], radius: 1 mm, description: "the scope's tip, as a 1 mm ball"}

objectives:
  - frame: gaze                    # follow the command (as Table I's {g} row, without its intervals)
    target: command
    weights: [H, H, H, L, L, H]
  - frame: joints
    weights: L

constraints:
  - kind: joint-limits
  - kind: keep-out                 # the tip stays out of the organ, 2 mm from its surface
    name: organ
    geometry: tip
    region: {mesh: {file: meshes/organ.stl}}
    margin: 2 mm

protocol:
  steps: 100
  command: [1, 0, 0, 0, 0, 0]

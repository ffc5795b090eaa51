# envelope-elbow: pivot-gaze through a port on the Panda (virtual RCM), with its forearm kept out
# of a box: the patient's shoulder and the table edge beside the port, which the arm swings toward
# as the view pivots (docs/envelopes.md). The forearm is a part the robot file names (its
# geometry: section): a capsule of 60 mm radius from the elbow (frame `elbow`, on the axis of
# joint 4) to the wrist; the box is given in the scene frame
# `patient`, so that a registration can move it at run time (Controller.set_scene_pose). Near the
# end of the pivot the arm's redundancy keeps the forearm 10 mm from the box while the view keeps
# turning. Run on robots/panda-laparoscope.yaml.
name: envelope-elbow
description: rcm-pivot-gaze with the Panda's forearm kept 10 mm out of a box (patient and table).
command: gaze

scene:
  patient: {pose: [], description: "the patient and table, registered to the robot's base (here: the base)"}

objectives:
  - frame: gaze
    target: command
    weights: [L, L, L, H, H, H]
  - frame: joints
    weights: L

constraints:
  - kind: rcm
    name: port
    frame: tool
    port: [0, 0, 0]
    bound: 0.5 mm
  - kind: joint-limits
  - kind: keep-out
    name: patient
    geometry: forearm
    scene: patient
    region: {box: {center: [150, 250, 50], size: [300, 200, 300]}}
    margin: 10 mm

protocol:
  steps: 100
  command: [0, 0, 0, 0.01, 0, 0]

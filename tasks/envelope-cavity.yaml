# envelope-cavity: a Panda arm holding a laparoscope through a port (virtual RCM), with two safety
# motion envelopes (docs/envelopes.md): the shaft's distal 100 mm stays inside the abdominal
# cavity (the closed dome tasks/meshes/cavity.stl, made by examples/make_meshes.py) 5 mm from its
# wall, and the scope's tip stays 3 mm away from an organ (a sphere of 22 mm radius) that lies
# near its path. The command moves the gaze point along gaze x as in Section V; by the organ the
# tip slides around it. Run on robots/panda-laparoscope.yaml.
name: envelope-cavity
description: rcm-translate-gaze with the shaft kept inside a cavity and the tip out of an organ.
command: gaze

geometry:
  shaft: {frame: tool, segment: [[0, 0, -350], [0, 0, -250]], radius: 5 mm, description: "the scope's distal 100 mm"}
  tip: {frame: camera, point: [0, 0, 0], radius: 2 mm}

objectives:
  - frame: gaze
    target: command
    weights: [H, H, H, L, L, H]
  - frame: joints
    weights: L

constraints:
  - kind: rcm                      # the shaft through the port: the virtual remote centre of motion
    name: port
    frame: tool
    port: [0, 0, 0]
    bound: 0.5 mm
  - kind: joint-limits
  - kind: keep-in                  # the shaft inside the cavity, 5 mm from its wall
    name: cavity
    geometry: shaft
    region: {mesh: {file: meshes/cavity.stl}}
    margin: 5 mm
  - kind: keep-out                 # the tip 3 mm from the organ
    name: organ
    geometry: tip
    region: {sphere: {center: [-28, 35, -168], radius: 22 mm}}
    margin: 3 mm

protocol:
  steps: 100
  command: [1, 0, 0, 0, 0, 0]

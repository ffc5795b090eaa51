# The task-deficient 5-axis robot of Section V-B: the PLRCM with its base axes held to
# +-0.0001 mm of motion per step (the paper's footnote 1). q keeps all 8 entries.
extend: plrcm.yaml
name: plrcm-distal
description: PLRCM with the XYZ stage locked; 5 free axes (theta4 theta5 d6 theta7 theta8).
lock:
  d1: 0.0001
  d2: 0.0001
  d3: 0.0001

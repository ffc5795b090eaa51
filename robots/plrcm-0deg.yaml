# The PLRCM holding a 0-degree (straight) laparoscope, for Section VI's coaxial-joint split:
# instrument rotation (theta7) and camera rotation (theta8) share one axis.
extend: plrcm.yaml
name: plrcm-0deg
description: PLRCM with a 0-degree laparoscope; camera calibration T(z, -165.464 mm) R(x, 180 deg).
constants:
  camera_tilt: 180 deg

# Calibration of the lab robot from a free sweep and three known loads
# (softobs calibrate CAL.yaml -o calibrated.yaml; docs/calibrate.md).
calibration:
  logs:
    - log: sweep.csv.gz          # free motion
    - log: load_disc2.csv.gz
      loads:
        - {disc: 2, rim_deg: 180, force: [0, 0.3, 0], start: 0.5, end: 20.0, ramp: 0.2}
    - log: load_disc3.csv.gz
      loads:
        - {disc: 3, rim_deg: 90, force: [0.25, 0, 0], start: 0.5, end: 20.0, ramp: 0.2}
    - log: load_disc4.csv.gz
      loads:
        - {disc: 4, rim_deg: 180, force: [0, -0.21, -0.21], start: 0.5, end: 20.0, ramp: 0.2}
  parameters: [springs, joint_stiffness, rest, damping, markers]
  prior: {springs: 0.3, joint_stiffness: 0.5, rest: 0.05, damping: 0.5, markers: 0.005}

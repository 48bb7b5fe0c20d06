# Thesis chapter 8.3: point-mass payload carried by three identical drones (docs/model.md).
# The thesis does not state the controller gains behind its fmincon references (8.12-8.14);
# the chapter 7 gains are used here, so the commanded references differ from the printed ones.
name: point-mass experiment (thesis ch. 8.3)
gravity: 9.81
drones:
  - {name: uav1, mass: 0.67, cable_length: 1.65, max_thrust: 10.0, power_coeff: 1.0}
  - {name: uav2, mass: 0.67, cable_length: 1.02, max_thrust: 10.0, power_coeff: 1.0}
  - {name: uav3, mass: 0.67, cable_length: 0.98, max_thrust: 10.0, power_coeff: 1.0}
payload:
  mass: 0.41
  attachments: [[0, 0, 0], [0, 0, 0], [0, 0, 0]]   # a point mass: every cable at the COM
constraints:
  safe_distance: 0.70
  equal_altitude: true        # the thesis' lab constraint
controller:
  model: pd
  kp: [9, 6, 9]
  kd: [3.75, 2.25, 2.25]
  kp_coupling: [2.25, 2.25, 2.25]
  kd_coupling: [1.05, 1.05, 1.05]
  delay: 0.04
mission:
  waypoints:
    - {t: 0.0, position: [0, 0, 0.6], rpy_deg: [0, 0, 0]}

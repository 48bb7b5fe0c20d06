# Calibration example (docs/calibration.md): three drones carrying a rigid triangular board
# (0.41 kg, like the thesis' whiteboard experiment) whose centre of mass sits off the
# attachments' centroid and 4 cm below their plane. `payload.attachments` are the TRUE r_i
# used by `formation-opt simulate-log` (drones 1-2-3 clockwise seen from above, so the
# eq. 8.7 attachment frame has z up); `formation-opt calibrate` compares its estimate
# against them (in the frame defined here) and reports the rotation between the frames.
name: calibration example, 3 drones, triangular board
gravity: 9.81
drones:
  - {name: uav1, mass: 0.67, cable_length: 1.20, max_thrust: 10.0, power_coeff: 1.0}
  - {name: uav2, mass: 0.67, cable_length: 1.00, max_thrust: 10.0, power_coeff: 1.0}
  - {name: uav3, mass: 0.67, cable_length: 1.00, max_thrust: 10.0, power_coeff: 1.0}
payload:
  mass: 0.41
  attachments:              # r_i: COM -> attachment i, payload frame (m)
    - [ 0.45,  0.05, 0.04]
    - [-0.25, -0.32, 0.04]
    - [-0.25,  0.38, 0.04]
constraints:
  safe_distance: 0.70
controller:
  model: pd
  kp: [9, 6, 9]             # the thesis' chapter 7 gains
  kd: [3.75, 2.25, 2.25]
  kp_coupling: [2.25, 2.25, 2.25]
  kd_coupling: [1.05, 1.05, 1.05]
  delay: 0.04

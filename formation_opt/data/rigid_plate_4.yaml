# A rigid rectangular plate (0.8 m x 0.6 m, 0.9 kg) carried by four drones at its corners,
# with its centre of mass 5 cm off centre and 3 cm below the attachment plane.
# Waypoints tilt and yaw the plate along a short flight.
name: rigid plate, 4 drones
gravity: 9.81
drones:
  - {name: cf1, mass: 0.60, cable_length: 1.0, max_thrust: 12.0, power_coeff: 1.0}
  - {name: cf2, mass: 0.60, cable_length: 1.0, max_thrust: 12.0, power_coeff: 1.0}
  - {name: cf3, mass: 0.60, cable_length: 1.0, max_thrust: 12.0, power_coeff: 1.0}
  - {name: cf4, mass: 0.60, cable_length: 1.0, max_thrust: 12.0, power_coeff: 1.0}
payload:
  mass: 0.90
  attachments:            # r_i: COM -> corner i, payload frame (m)
    - [ 0.35,  0.30, 0.03]
    - [-0.45,  0.30, 0.03]
    - [-0.45, -0.30, 0.03]
    - [ 0.35, -0.30, 0.03]
  # A uniform 0.8 x 0.6 x 0.02 m box of the plate's mass (kg m^2 about the COM, payload frame:
  # 0.0270, 0.0480, 0.0750); the 5 cm COM offset of a loaded plate is not in this estimate.
  inertia: {box: [0.8, 0.6, 0.02]}
constraints:
  safe_distance: 0.8
  min_altitude: 0.3
controller:
  model: pd
  kp: [9, 9, 12]
  kd: [4, 4, 5]
  kp_coupling: [1.5, 1.5, 1.5]
  kd_coupling: [0.5, 0.5, 0.5]
  delay: 0.02
mission:
  waypoints:
    - {t: 0.0,  position: [0.0, 0.0, 1.0], rpy_deg: [0, 0, 0]}
    - {t: 4.0,  position: [1.0, 0.0, 1.2], rpy_deg: [0, 10, 0]}
    - {t: 8.0,  position: [2.0, 1.0, 1.2], rpy_deg: [-10, 0, 30]}
    - {t: 12.0, position: [2.0, 2.0, 1.0], rpy_deg: [5, 5, 90]}
    - {t: 16.0, position: [1.0, 2.0, 1.0], rpy_deg: [0, 0, 60]}
trajectory:
  dynamic: true           # dynamic formations and references that invert the controller (README,
                          # "Dynamic references"); false: quasi-static eq. 8.2 references

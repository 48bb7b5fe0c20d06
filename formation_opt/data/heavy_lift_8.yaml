# Heavy lift: eight drones carry a 3 kg ring-shaped frame (radius 0.5 m), attachments on the ring.
name: heavy lift, 8 drones
gravity: 9.81
drones:
  - {name: uav1, mass: 1.2, cable_length: 1.5, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav2, mass: 1.2, cable_length: 1.3, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav3, mass: 1.2, cable_length: 1.5, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav4, mass: 1.2, cable_length: 1.3, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav5, mass: 1.2, cable_length: 1.5, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav6, mass: 1.2, cable_length: 1.3, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav7, mass: 1.2, cable_length: 1.5, max_thrust: 25.0, power_coeff: 0.9}
  - {name: uav8, mass: 1.2, cable_length: 1.3, max_thrust: 25.0, power_coeff: 0.9}
payload:
  mass: 3.0
  attachments:
    - [0.5000, 0.0000, 0.05]
    - [0.3536, 0.3536, 0.05]
    - [0.0000, 0.5000, 0.05]
    - [-0.3536, 0.3536, 0.05]
    - [-0.5000, 0.0000, 0.05]
    - [-0.3536, -0.3536, 0.05]
    - [-0.0000, -0.5000, 0.05]
    - [0.3536, -0.3536, 0.05]
  # A thin ring of radius 0.5 m and 3 kg (kg m^2 about the COM, payload frame):
  # m r^2 / 2 about the in-plane axes, m r^2 about its axis.
  inertia: [0.375, 0.375, 0.75]
constraints:
  safe_distance: 0.9
  min_altitude: 0.5
controller:
  model: pd
  kp: [12, 12, 15]
  kd: [5, 5, 6]
  kp_coupling: [1.0, 1.0, 1.0]
  kd_coupling: [0.4, 0.4, 0.4]
  delay: 0.03
mission:
  waypoints:
    - {t: 0.0, position: [0, 0, 1.5], rpy_deg: [0, 0, 0]}
    - {t: 6.0, position: [3, 0, 2.0], rpy_deg: [0, 8, 0]}
    - {t: 12.0, position: [3, 3, 2.0], rpy_deg: [8, 0, 45]}
    - {t: 18.0, position: [0, 3, 1.5], rpy_deg: [0, 0, 90]}
trajectory:
  dynamic: true           # dynamic formations and references that invert the controller (README,
                          # "Dynamic references"); false: quasi-static eq. 8.2 references
  max_speed: 1.0          # m/s: the segments stretch from 6 s to about 8-11 s

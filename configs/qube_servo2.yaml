# Quanser QUBE-Servo 2 with its rotary pendulum module: the shipped default rig.
# Figures from Quanser's published QUBE-Servo 2 tables and courseware (docs/contract.md, rig file).
name: qube-servo-2
plant:
  J0: 2.2879e-4    # arm about the motor axis: m_arm L0^2 / 3 = 0.095 kg * (0.085 m)^2 / 3
  J1: 3.3282e-5    # pendulum about its centre of mass: m1 Lp^2 / 12 = 0.024 kg * (0.129 m)^2 / 12
  m1: 0.024        # pendulum mass, kg (Quanser table)
  L0: 0.085        # arm length, motor axis to pendulum pivot, m (Quanser table)
  l1: 0.0645       # pivot to pendulum centre of mass: Lp / 2 = 0.129 m / 2
  C0: 1.0e-3       # arm viscous friction, N m s/rad (courseware's heuristic value)
  C1: 5.0e-5       # pendulum viscous friction, N m s/rad (courseware's heuristic value)
  k: 0.042         # motor torque / back-emf constant, N m/A = V s/rad (Quanser table)
  R: 8.4           # armature resistance, ohm (Quanser table)
  J_M: 4.0e-6      # rotor inertia, kg m^2 (Quanser table)
  B_M: 0.0         # motor term of (9-2); the arm friction is all in C0
  g: 9.81
sensors:
  sample_time: 0.002   # s: 500 Hz, the courseware's controller rate
  alpha_cpr: 2048      # 512-line encoders in quadrature (Quanser table)
  beta_cpr: 2048
actuator:
  v_max: 10.0          # V, Quanser's recommended limit
  delay: 0

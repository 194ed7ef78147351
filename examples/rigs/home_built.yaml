# A home-built Furuta pendulum (never seen by the tests): a 12 V gearmotor, a 3D-printed
# arm and a 25 cm aluminium rod, 1 kHz loop, 1200-count encoders.
name: home-built
plant:
  J0: 6.0e-4
  J1: 1.1e-4
  m1: 0.035
  L0: 0.12
  l1: 0.11
  C0: 1.5e-3
  C1: 8.0e-5
  k: 0.09
  R: 6.0
  J_M: 2.0e-5
  B_M: 0.0
  g: 9.81
sensors:
  sample_time: 0.001
  alpha_cpr: 1200
  beta_cpr: 1200
actuator:
  v_max: 12.0
  delay: 1

# A student-built Furuta pendulum (not used in any tuning): a 24 V DC motor with a
# long aluminium arm and a heavier 30 cm pendulum, a 250 Hz microcontroller loop.
name: student-built
plant:
  J0: 1.6e-3
  J1: 2.4e-4
  m1: 0.08
  L0: 0.20
  l1: 0.15
  C0: 3.0e-3
  C1: 1.5e-4
  k: 0.12
  R: 4.0
  J_M: 3.0e-5
  B_M: 0.0
  g: 9.81
sensors:
  sample_time: 0.004
  alpha_cpr: 4096
  beta_cpr: 4096
actuator:
  v_max: 24.0
  delay: 1

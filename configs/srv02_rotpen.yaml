# Quanser SRV02 servo (high gear) with the ROTPEN rotary pendulum module and the
# 12-inch (medium) pendulum: a geared lab rig of a very different scale from the
# QUBE: an arm 2.5x longer, a pendulum 5x heavier, and a 70:1 gearbox.
# Figures from Quanser's SRV02 and ROTPEN user manuals / courseware tables:
#   motor Rm = 2.6 ohm, kt = km = 7.68e-3, rotor Jm = 3.9e-7 kg m^2, efficiencies
#   eta_m = 0.69 and eta_g = 0.90, gear ratio Kg = 70 (14 x 5 high gear);
#   arm mr = 0.257 kg, Lr = 0.2159 m, damping Dr = 0.0024 N m s/rad;
#   pendulum mp = 0.127 kg, Lp = 0.337 m, damping Dp = 0.0024 N m s/rad;
#   4096-count encoders, +-10 V amplifier command.
# The gearbox maps onto the model (9-2) with one motor constant k and one
# resistance R that reproduce both the input gain and the back-emf damping seen at
# the arm: k/R = eta_g eta_m Kg kt / Rm and k^2/R = eta_g eta_m Kg^2 kt km / Rm,
# hence k = Kg km = 0.5376 and R = Rm / (eta_g eta_m) = 4.1868 ohm.
name: srv02-rotpen
plant:
  J0: 3.9933e-3    # arm about the motor axis: mr Lr^2 / 3 = 0.257 * 0.2159^2 / 3
  J1: 1.2019e-3    # pendulum about its centre of mass: mp Lp^2 / 12 = 0.127 * 0.337^2 / 12
  m1: 0.127        # pendulum mass, kg
  L0: 0.2159       # arm length, motor axis to pendulum pivot, m
  l1: 0.1685       # pivot to centre of mass: Lp / 2
  C0: 2.4e-3       # Dr, N m s/rad
  C1: 2.4e-3       # Dp, N m s/rad
  k: 0.5376        # Kg km (see header)
  R: 4.1868        # Rm / (eta_g eta_m) (see header)
  J_M: 1.7199e-3   # rotor reflected through the gears: eta_g Kg^2 Jm = 0.9 * 70^2 * 3.9e-7
  B_M: 0.0
  g: 9.81
sensors:
  sample_time: 0.002   # s: 500 Hz, the courseware's controller rate
  alpha_cpr: 4096      # 1024-line encoders in quadrature
  beta_cpr: 4096
actuator:
  v_max: 10.0          # V
  delay: 1             # one sample of DAQ read/compute/write latency (assumed)

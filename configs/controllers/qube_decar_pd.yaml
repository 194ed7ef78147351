# The PD controller that balanced the real QUBE-Servo 2 of the logs in
# data/qube2_decar_upright/ (DECAR, McGill: decargroup/closed_loop_koopman, MIT licence).
# Source: that data's README.md (from the C program that ran it, decargroup/quanser_qube)
# and its controller.toml (kp_theta 2.0, kd_theta 2.0, kp_alpha 35.0, kd_alpha 3.0).
# The law is written in the log's own angles: the arm is the log's `theta` (rip's alpha),
# the pendulum its `alpha` (0 upright), which is minus rip's beta.
sample_time: 0.002                               # s: 500 Hz
angles: {alpha_sign: 1, beta_sign: -1, beta_offset: 0}
law: pd                                          # u = -(kp . e + kd . d) + feedforward, e = reference - reading
kp: {alpha: 2.0, beta: 35.0}                     # V/rad: kp_theta, kp_alpha of controller.toml
kd: {alpha: 2.0, beta: 3.0}                      # V s/rad: kd_theta, kd_alpha
velocity: {filter: backward-euler, tau: 50.0}    # the program's derivative filter, rad/s (not in the toml)
reference: {alpha: target_theta, beta: target_alpha}
feedforward: feedforward                         # the excitation voltage added after the PD
v_max: 10.0                                      # V: the amplifier's clamp
delay: 0                                         # written in the sample its readings were taken
voltage: applied                                 # plant_input is what the motor saw (clamped)

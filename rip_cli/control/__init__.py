"""Design on the linear model: the sampled closed loop's stability and margins, LQR / DLQR /
pole placement, and the C export of the verified loop."""

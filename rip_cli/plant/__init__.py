"""The plant: the nonlinear model of the notes (9-1)…(9-7), rig files, physical checks of
rho, and the linear model (9-14)…(9-18) with its zero-order-hold sample."""

"""The digital closed loop as it runs on the rig: the integrator, ClosedLoop, the controllers
and laws it runs (linear law, inner-loop feedback, swing-up law, controller files), the registry
they come from, and the rig simulation (excitations, encoders, dropouts).

The swing-up *law* is here because the registry builds it like every other controller; its
design and checks, which screen candidates with the verification engine, are :mod:`rip_cli.swingup`."""

"""The swing-up from hanging: its design (parameters, catch region, tuning screen), its checks
and its verification. Above :mod:`rip_cli.verify`, because its design screens candidates with
the verification engine."""

"""Identification from encoder logs: reading logs, differentiation, the seed's regressions
(9-8)…(9-13), instruments under a controller, delays, advice, the output-error refinement over
windows, and the judgement of held-out logs (prediction, closed-loop replay)."""

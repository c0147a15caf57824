"""Risk of instability under uncertainty: distributions, estimators of P(unstable),
sensitivities, reliability-based design and risk files."""

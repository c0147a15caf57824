"""Criticality of the Hopf bifurcation on the stability boundary: the first Lyapunov
coefficient (lyapunov.py), the predicted limit cycle (limit_cycle.py), the Note's fast
path (hopf.py) and the criticality map over its domain (map.py)."""

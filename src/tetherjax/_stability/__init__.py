"""Exact stability: Routh-Hurwitz tests and the critical gradient."""

"""Nonlinear simulation of Eqs. (1)-(8) with diffrax."""

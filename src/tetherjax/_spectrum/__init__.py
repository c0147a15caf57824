"""Eigenvalues: the characteristic polynomial and its roots."""

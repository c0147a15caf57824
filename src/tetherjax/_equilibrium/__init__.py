"""Steady states (the Note's closed form, Eqs. (10)-(14))."""

"""Linearisation about the steady state (the Note's Eqs. (15)-(16))."""

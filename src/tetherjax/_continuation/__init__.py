"""Continuation: following steady states (and, later, cycles) through parameters."""

"""Stability boundaries in any parameter, with implicit gradients."""

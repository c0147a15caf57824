"""Dask clusters (see client.py)."""

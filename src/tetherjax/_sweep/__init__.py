"""N-D sweeps: the tiled engine, sharding, crash-safe stores and sweep files."""

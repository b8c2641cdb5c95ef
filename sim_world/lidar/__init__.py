"""The simulated 2-D LiDAR: its spec and precomputed geometry (:mod:`sim_world.lidar.spec`),
the ray casts (:mod:`sim_world.lidar.cast`) and the pruned kernels behind them
(:mod:`sim_world.lidar.prune`).
"""

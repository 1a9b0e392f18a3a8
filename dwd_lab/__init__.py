"""Experiments on the robot: the demo, the fault suite, soak, tracking studies, benches.

The robot computer never needs this package; it may use the simulator (dwd_sim) directly.
"""

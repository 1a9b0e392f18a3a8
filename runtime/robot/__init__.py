"""The robot: the state table, engagement, calibration, attached modules, the safety monitor."""

# The simulator as `dwd bench faults` and the fault tests run it: the shipped defaults
# (dwd_sim/default_sim.yaml) but for convex-concave features that repeat every 30°, so a
# path engages within a twelfth of a turn and each scenario's set-up (ATTACH of an arm and
# an end-effector) takes seconds, not the paper's ~10 s per path. Nothing a fault reaction
# depends on is changed.
engage:
  motor_arm: {lobes: 12}
  arm_ee: {lobes: 12}

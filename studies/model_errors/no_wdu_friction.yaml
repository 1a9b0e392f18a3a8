# Model-error study: the Wire Detach Units without friction (the paper's ±16 N band gone;
# the gearbox's own dry friction stays). dwd bench tracking --sim-config THIS
wdu: {friction_n: 0.0, friction_per_tension: 0.0}

# Model-error study: the continuum arm's seven units tied to their masters, so the
# estimator's equal-angle assumption is true (about 1 mrad of constraint give remains).
joints: {enforce_assumed: [continuum_arm]}

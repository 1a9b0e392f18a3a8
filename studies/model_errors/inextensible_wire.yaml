# Model-error study: an inextensible rope instead of the Vectran wire's EA (the study runs
# it with --estimator stiff: a stretch the wire does not have would be an error of its own).
wire: {axial_stiffness_n: null}

# Model-error study: the motors' gearbox without dry friction (1.9 N of wire tension).
motor: {coulomb_nm: 0.0}

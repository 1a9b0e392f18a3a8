# Model-error study: the winding radius stays at the motor-unit's 16 mm.
wire: {radius_growth: false}

"""One control period of a module: the generated step, its gains, their stability, trajectories."""

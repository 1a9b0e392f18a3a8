# Model-error study: noise-free velocity feedback.
motor: {velocity_noise_rad_s: 0.0}

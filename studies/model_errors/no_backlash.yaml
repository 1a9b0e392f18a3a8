# Model-error study: the convex-concave features without play.
engage: {motor_arm: {backlash_rad: 0.0}, arm_ee: {backlash_rad: 0.0}}

# Model-error study: every realism term above off at once (the floor of what control and
# estimation leave; rotor inertia, wire loss, gear drag and the torque limits stay).
wdu: {friction_n: 0.0, friction_per_tension: 0.0}
motor: {coulomb_nm: 0.0, encoder_counts_per_rev: null, feedback_latency_s: 0.0,
        velocity_noise_rad_s: 0.0}
wire: {axial_stiffness_n: null, radius_growth: false}
engage: {motor_arm: {backlash_rad: 0.0}, arm_ee: {backlash_rad: 0.0}}
joints: {enforce_assumed: [continuum_arm]}

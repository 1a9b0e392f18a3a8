# Model-error study: exact motor angles (the CAN frame's uint16 stays: it is the protocol).
motor: {encoder_counts_per_rev: null}

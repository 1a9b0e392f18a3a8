# Model-error study: no sampling-to-reply latency inside the motor.
motor: {feedback_latency_s: 0.0}

"""A running robot: the loop, the session and its queue, the recording glue, opening it all."""

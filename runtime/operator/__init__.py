"""What the operator drives: the command table, the console, scripts, replay and the viewer."""

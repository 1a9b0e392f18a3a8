"""What the operator drives: the command table, console, scripts, `dwd run`, replay, viewer."""

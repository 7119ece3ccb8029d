"""Mission execution: the state machine table (machine.py), the executor that runs it (executor.py),
the setpoint streamer and watchdog (streamer.py), and the planner worker process (planner_process.py)."""

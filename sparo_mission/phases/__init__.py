"""One small module per mission phase, each with the same interface:

    async def run(ctx: PhaseContext) -> PhaseResult

A phase sets what the 100 Hz streamer sends (`ctx.stream(source)`, `source(t_s) -> Setpoint`
with t_s the time since the source was set), awaits conditions on telemetry, and returns the
trigger of the next transition (see sparo_mission.execution.machine). It runs as a task that lives
and dies with its state: leaving the state cancels it, so clean-up goes in `finally`.
"""

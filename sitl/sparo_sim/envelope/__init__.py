"""The perching envelope (paper Figs. 8-9) measured by seeded Monte-Carlo perches in the physics.

    scenario.py  what a sweep flies (blocks over diameter, section, angle, mass, speed; seeds)
    perch.py     one headless perch (physics + controller, no MAVLink): outcome and why it failed
    sweep.py     the perches in a local process pool or on a Dask distributed cluster
    summary.py   runs -> the measured envelope (``sparo-envelope/1`` JSON, read by sparo-mission)
    report.py    success map PNG (Fig. 9 style) and the markdown table beside the paper
    cli.py       ``sparo-sim envelope``
"""

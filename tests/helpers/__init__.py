"""Test helpers, in one place (tests/conftest.py puts this package on the path):

    fake_vehicle  FakeVehicle (a kinematic vehicle + branch + winding gripper behind the VehiclePort),
                  FakePlanner (a cubic to the anchor), fast_mission (the default mission, short times)
    flights       whole missions against the fake vehicle on the event loop's clock: fly, phases,
                  events, until_state
    missions      the repository, the packaged missions, small mission files for the simulator
    sim           the simulated ArduCopter: a raw pymavlink client, waits on its true state, the
                  in-process simulator stepped by its own clock (make_sim, take_off, fly)
    system        the real application path (planner process, MAVSDK link) against the simulator
                  subprocess: fly, wait_phase, Flight
"""

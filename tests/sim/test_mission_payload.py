"""The simulator flies the mission's whole mass: `vehicle.mass_kg` (vehicle with gripper and battery)
plus `vehicle.payload_kg`, as the application plans it."""
from sparo_sim.physics import Physics
from sparo_sim.world import World


def test_the_mission_payload_is_carried():
    world = World.from_mission({"vehicle": {"mass_kg": 2.3, "payload_kg": 1.0}})
    frame = Physics.frame_for(world)
    assert frame.mass_kg == 2.3 and frame.total_mass_kg == 3.3
    # --payload-kg (an extra the mission does not know of) comes on top
    assert Physics.frame_for(world, payload_kg=0.5).total_mass_kg == 3.8


def test_no_payload_key_is_no_payload():
    assert Physics.frame_for(World.from_mission({"vehicle": {"mass_kg": 2.3}})).total_mass_kg == 2.3

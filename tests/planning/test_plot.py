"""The --plot figure is written (Agg backend, no display needed)."""
from sparo_mission.planning.plot import plot_trajectory


def test_plot_writes_png(results, scenarios, settings, vehicle, tmp_path):
    start, anchor, obstacles = scenarios["pole"]
    out = plot_trajectory(results["pole"], {"anchor_m": anchor, "obstacles": obstacles, "settings": settings,
                                            "vehicle": vehicle}, tmp_path / "pole.png")
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000


def test_plot_accepts_mission_and_target(results, scenarios, settings, vehicle, gripper, tmp_path):
    """The CLI calls plot_trajectory(result, mission, target, path)."""
    from sparo_mission.mission.config import (Mission, PerchSettings, ReleaseSettings, SafetySettings,
                                              Target)

    start, anchor, obstacles = scenarios["pole"]
    target = Target(name="pole-1", anchor_m=anchor, diameter_m=0.06)
    mission = Mission(name="pole", vehicle=vehicle, gripper=gripper, planner=settings, perch=PerchSettings(),
                      release=ReleaseSettings(), safety=SafetySettings(), start_m=start, targets=(target,),
                      obstacles=obstacles)
    out = plot_trajectory(results["pole"], mission, target, tmp_path / "m.png")
    assert out.read_bytes()[:4] == b"\x89PNG"

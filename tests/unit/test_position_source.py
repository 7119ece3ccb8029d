"""The position gate's verdicts on what the autopilot reports (vehicle/position_source.py)."""
from __future__ import annotations

import math

from sparo_mission.mission import loader
from sparo_mission.mission.config import PerchSettings
from sparo_mission.vehicle import position_source as ps

GOOD_EKF = ps.EkfStatus(flags=0x33F, velocity_ratio=0.01, pos_horiz_ratio=0.004, pos_vert_ratio=0.0)  # SITL 4.8
RTK = ps.GpsFix(fix_type=6, h_acc_m=0.010, v_acc_m=0.015)


def verdict(xy=3, z=1, ekf=GOOD_EKF, gps=RTK, extnav=None, tol=0.02):
    return ps.assess(ps.PositionReport(source_xy=xy, source_z=z, ekf=ekf, gps=gps, extnav=extnav), tol)


def test_tolerance_defaults_to_half_the_claws_capture_half_width_and_is_a_perch_key():
    assert PerchSettings().position_tolerance_m == 0.02
    data = {"name": "x", "vehicle": {"mass_kg": 2.3}, "start_m": [0, 0, 1.5],
            "targets": [{"name": "b", "anchor_m": [1, 0, 2.5], "diameter_m": 0.04}]}
    assert loader.from_dict({**data, "perch": {"position_tolerance_m": 0.05}}).perch.position_tolerance_m == 0.05
    assert any("position_tolerance_m" in p for p in loader.schema_problems({**data, "perch": {"position_tolerance_m": -1}}))


def test_rtk_fixed_at_one_centimetre_passes_with_its_numbers():
    v = verdict()
    assert v.ok and v.accuracy_m == 0.010
    assert v.line == ("position source GPS (EK3_SRC1_POSXY 3): fix RTK fixed, h_acc 0.010 m, v_acc 0.015 m; "
                      "the perch needs <= 0.020 m (perch.position_tolerance_m)")


def test_plain_gps_is_refused_whatever_accuracy_it_claims_and_rtk_too_coarse_as_well():
    plain = verdict(gps=ps.GpsFix(3, 1.5, 1.5))
    assert not plain.ok and "fix 3D, h_acc 1.500 m" in plain.line and "an RTK fixed solution is needed" in plain.line
    # ArduCopter 4.8 SITL's default: RTK fixed (fix 6) but 0.3 m
    coarse = verdict(gps=ps.GpsFix(6, 0.3, 0.3))
    assert not coarse.ok and "0.300 m is coarser than the perch tolerance" in coarse.line
    assert verdict(gps=ps.GpsFix(6, 0.3, 0.3), tol=0.5).ok
    # vertical accuracy counts only when the height comes from the GPS too
    assert verdict(gps=ps.GpsFix(6, 0.01, 0.05)).ok
    assert not verdict(z=ps.SOURCE_GPS, gps=ps.GpsFix(6, 0.01, 0.05)).ok
    assert not verdict(gps=ps.GpsFix(6, math.nan, math.nan)).ok            # accuracy not reported
    assert "4.0 s old" in verdict(gps=ps.GpsFix(6, 0.01, 0.01, age_s=4.0)).line


def test_the_ekf_vetoes_a_good_source():
    assert "test ratio position (horizontal) 0.70" in verdict(ekf=ps.EkfStatus(0x33F, 0.1, 0.7, 0.1)).line
    const_pos = verdict(ekf=ps.EkfStatus(0xA7, 0.0, 0.0, 0.0))              # SITL before GPS is used
    assert not const_pos.ok and "constant-position mode" in const_pos.line and "absolute horizontal" in const_pos.line
    assert "GPS glitching" in verdict(ekf=ps.EkfStatus(0x33F | ps.EKF_GPS_GLITCHING, 0, 0, 0)).line
    assert "no EKF_STATUS_REPORT" in verdict(ekf=None).line


def test_external_navigation_by_its_stream_and_the_ekf():
    fresh = ps.ExtNavStream(rate_hz=50.0, age_s=0.02, sigma_m=0.001)
    v = verdict(xy=6, z=6, gps=None, extnav=fresh)
    assert v.ok and "external navigation (EK3_SRC1_POSXY 6): 50 Hz, 20 ms old, sigma 0.001 m" in v.line
    assert "stale (0.50 s" in verdict(xy=6, z=6, gps=None, extnav=ps.ExtNavStream(50.0, 0.5)).line
    assert "5.0 Hz, below 10 Hz" in verdict(xy=6, z=6, gps=None, extnav=ps.ExtNavStream(5.0, 0.05)).line
    assert "0.050 m is coarser" in verdict(xy=6, z=6, gps=None, extnav=ps.ExtNavStream(50.0, 0.02, 0.05)).line
    unseen = verdict(xy=6, z=6, gps=None, extnav=None)
    assert unseen.ok and "judged by the EKF alone" in unseen.line
    assert not verdict(xy=6, z=6, gps=None, extnav=None, ekf=ps.EkfStatus(0xA7, 0, 0, 0)).ok


def test_no_source_or_unknown_sources_are_refused():
    assert "no horizontal position source" in verdict(xy=0).line
    assert "EK3_SRC1_POSXY not read" in verdict(xy=None, z=None).line

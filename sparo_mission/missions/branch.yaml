# Default mission: perch under a tree branch, dwell, open by yawing, detach, land.
# World frame ENU (x east, y north, z up), metres, origin at home. See docs/mission-file.md.
name: branch-perch
vehicle:
  mass_kg: 2.3              # the vehicle ready to fly: quadrotor + SPARO (290 g) + battery, as in the paper
  payload_kg: 0.0           # carried on top (a sensor...); planner, envelope and holding limit use the sum
  max_speed_m_s: 2.0
  max_accel_m_s2: 4.0
  max_body_rate_deg_s: 120
  thrust_min_n: 5.0
  thrust_max_n: 45.0
gripper:
  tip_offset_m: [0.0, 0.0, 0.18]   # r_tip in body FLU: SPARO on top, tip 18 cm above the centre
  length_m: 0.125                  # l_g  } alpha_min = 90 deg - atan(l_g / 2 h_g) = 52 deg
  height_m: 0.08                   # h_g  }
planner:
  cone_angle_deg: 60               # alpha >= alpha_min
  kappa: 20
start_m: [0.0, 0.0, 1.5]
targets:
  - name: branch-1
    anchor_m: [2.0, 0.5, 2.5]
    diameter_m: 0.04
    axis_deg: 90                   # the branch runs north-south
    dwell_s: 5.0

# A horizontal pole with a sphere (a tree crown, a lamp) between the start and the anchor.
name: pole-with-obstacle
vehicle:
  mass_kg: 2.3
planner:
  obstacle_margin_m: 0.15          # delta in eq. (9)
start_m: [0.0, 0.0, 1.2]
targets:
  - name: pole-1
    anchor_m: [3.0, 0.0, 2.6]
    diameter_m: 0.10
    axis_deg: 90
    dwell_s: 5.0
obstacles:
  - center_m: [1.5, 0.0, 1.9]
    radius_m: 0.3

# A thin cable (8 mm) strung east-west, higher and farther than the branch.
name: cable-perch
vehicle:
  mass_kg: 2.3
start_m: [0.0, 0.0, 1.5]
targets:
  - name: cable-1
    anchor_m: [3.0, -1.0, 3.2]
    diameter_m: 0.008
    axis_deg: 0                    # the cable runs east-west
    dwell_s: 5.0

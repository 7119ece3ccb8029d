# Repeated perching: two branches in one flight.
name: two-branches
vehicle:
  mass_kg: 2.3
start_m: [0.0, 0.0, 1.5]
targets:
  - name: branch-1
    anchor_m: [2.0, 0.5, 2.5]
    diameter_m: 0.04
    dwell_s: 3.0
  - name: branch-2
    anchor_m: [3.5, 2.0, 2.7]
    diameter_m: 0.05
    dwell_s: 3.0

# A tiny campaign for the tests: 2 x 2 conditions of a shortened smoke scenario (0.9 s, fault
# at 0.7 s, Rs/Rr changed from 0.5 s), both observers, FTC on and off, fault-free twins:
# 4 points x 6 runs.
campaign:
  name: tiny
  base: ../scenarios/smoke.yaml
  sampling: grid
  observers: [lo, ekf]
  ftc: [true, false]
  twin: true
  set: {scenario.duration: 0.9, parameter_change.start: 0.5, parameter_change.end: 10.0}
axes:
  - key: [parameter_change.Rs_factor, parameter_change.Rr_factor]
    label: Rs_Rr_factor
    values: [1.0, 1.3]
  - key: 'faults.sensor[3].components[0].frequency_hz'
    label: fault_hz
    values: [15.0, 25.0]

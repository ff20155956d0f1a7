# Robustness of LO-FTC and EKF-FTC: 64 conditions drawn at random (seeded) from the axes below,
# each run with both observers, FTC on and off, and a fault-free twin per observer (6 runs per
# condition, 384 runs of 6 s). Report: docs/campaigns.md.
campaign:
  name: robustness
  base: ../scenarios/robust_base.yaml
  sampling: random
  samples: 64
  seed: 2026
  observers: [lo, ekf]
  ftc: [true, false]
  twin: true
axes:
  - key: reference.points
    label: profile
    names: [high, variable, low, reversal]
    values:
      - [[0.0, 0.0], [0.5, 0.0], [2.0, 100.0], [6.0, 100.0]]                          # high
      - [[0.0, 0.0], [0.5, 0.0], [1.5, 60.0], [2.5, 60.0], [3.0, 120.0], [4.5, 120.0],
         [5.0, 80.0], [6.0, 80.0]]                                                     # variable
      - [[0.0, 0.0], [0.5, 0.0], [1.0, 5.0], [6.0, 5.0]]                              # low 5 rad/s
      - [[0.0, 0.0], [0.5, 0.0], [1.5, 40.0], [3.5, 40.0], [4.5, -40.0], [6.0, -40.0]]  # reversal
  - key: 'faults.sensor[3]'
    label: fault
    names: [harmonic_15_35, harmonic_13_41, offset_a, gain_b]
    values:
      - {type: harmonic, channel: alpha_beta, start: 3.0,
         components: [{frequency_hz: 15.0, amplitude: 0.6, phase: 0.0},
                      {frequency_hz: 35.0, amplitude: 0.4, phase: 0.5}]}          # paper's tones
      - {type: harmonic, channel: alpha_beta, start: 3.0,
         components: [{frequency_hz: 13.0, amplitude: 0.6, phase: 0.0},
                      {frequency_hz: 41.0, amplitude: 0.4, phase: 0.5}]}          # other tones
      - {type: offset, channel: a, start: 3.0, bias: 0.5}
      - {type: gain, channel: b, start: 3.0, gain_error: -0.3}
  - key: [parameter_change.Rs_factor, parameter_change.Rr_factor]
    label: Rs_Rr_factor
    values: [0.7, 1.0, 1.5, 2.0]
  - key: ['faults.sensor[0].std', 'faults.sensor[1].std', 'faults.sensor[2].std']
    label: noise_std
    values: [0.02, 0.04]
  - key: vehicle.M_v
    label: vehicle_mass
    values: [120.0, 240.0]

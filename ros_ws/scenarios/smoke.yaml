# Short scenario for the tests (1 s): flux build-up, a speed ramp, the EV load, a harmonic
# sensor fault at 0.7 s. Same structure as paper.yaml, compressed in time.
scenario: {name: smoke, duration: 1.0, Ts: 2.0e-4, n_sub: 2, seed: 7}
load: {model: vehicle}
reference:
  points: [[0.0, 0.0], [0.35, 0.0], [0.85, 30.0], [1.0, 30.0]]
  phi_ref: 0.8
  flux_rise_time: 0.3
  smoothing: 0.05
faults:
  sensor:
    - {type: noise, channel: a, start: 0.0, std: 0.02}
    - {type: noise, channel: b, start: 0.0, std: 0.02}
    - {type: noise, channel: c, start: 0.0, std: 0.02}
    - type: harmonic
      channel: alpha_beta
      start: 0.7
      components: [{frequency_hz: 15.0, amplitude: 0.6, phase: 0.0}]
ftc: {enabled: true, fault_class: sensor, threshold: 0.3, n_confirm: 5, frequencies_hz: [15.0]}

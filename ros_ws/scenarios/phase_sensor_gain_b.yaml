# Issue 8: the paper scenario (to 16 s) with ONE phase-sensor fault instead of its harmonic: the
# phase-b current sensor's gain drops to 0.7 at 12 s. Expected: detected (zero sequence of the
# three sensors), phase b isolated within 50 ms, two-sensor operation (/control/ftc mode 3,
# phase 2). Other types/phases: scripts/robustness.sh --cases phase (robustness.phase_raw).
scenario: {name: phase_sensor_gain_b, duration: 16.0, Ts: 0.0002, n_sub: 2, seed: 1}
motor: {Rs: 1.275, Rr: 5.1498, Ls: 0.4991, Lr: 0.4331, Lm: 0.4331, J: 0.0035, p: 2, f_v: 0.0001}
parameter_change: {start: 14.0, end: 16.0, Rs_factor: 1.5, Rr_factor: 1.5}
load: {model: vehicle}
reference:
  points:
  - [0.0, 0.0]
  - [0.5, 0.0]
  - [3.0, 100.0]
  - [6.0, 100.0]
  - [7.0, 140.0]
  - [9.0, 140.0]
  - [10.5, 80.0]
  - [20.0, 80.0]
  phi_ref: 0.8
  flux_rise_time: 0.3
  smoothing: 0.1
faults:
  sensor:
  - {type: noise, channel: a, start: 0.0, std: 0.02}
  - {type: noise, channel: b, start: 0.0, std: 0.02}
  - {type: noise, channel: c, start: 0.0, std: 0.02}
  - {type: gain, gain_error: -0.3, channel: b, start: 12.0}
observers:
  lo: {tau_p: 0.001, gamma_r: 15.0}
  ekf:
    q_r: 1.0e-9
    p0: [0.01, 0.01, 1.0e-06, 1.0e-06, 0.01]
    phi_min: 0.2
    q: [1.0e-05, 1.0e-05, 1.0e-08, 1.0e-08, 0.002]
controller:
  mode: iolc
  iolc: {lambda_phi: 150.0, lambda_w: 40.0, Vdc: 540.0, integral: true, zoh_compensation: true}
ftc:
  enabled: true
  fault_class: sensor
  threshold: 0.3
  n_confirm: 5
  frequencies_hz: [15.0, 35.0]
  include_dc: true
  q: 1.0e-06
  r: 1.0
  gamma_r: 100.0
  arm_delay: 0.2
  zero_threshold: 0.1

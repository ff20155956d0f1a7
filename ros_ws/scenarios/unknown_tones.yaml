# Issue 8: the paper scenario with a harmonic sensor fault of two tones the FTC is NOT told
# (13 Hz 0.6 A, 41 Hz 0.4 A, eq. 7 on alpha-beta) and ftc.frequencies_hz: auto (up to max_tones
# identified online, AutoHarmonicEstimator, docs/ftc.md). Generated from paper.yaml by
# imftc_bringup.robustness.tones_raw.
scenario: {name: unknown_tones, duration: 20.0, Ts: 0.0002, n_sub: 2, seed: 1}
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
  - type: harmonic
    channel: alpha_beta
    start: 12.0
    components:
    - {frequency_hz: 13.0, amplitude: 0.6, phase: 0.0}
    - {frequency_hz: 41.0, amplitude: 0.4, phase: 0.5}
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
ftc: {enabled: true, fault_class: sensor, threshold: 0.3, n_confirm: 5, frequencies_hz: auto, include_dc: true,
  q: 1.0e-06, r: 1.0, gamma_r: 100.0, arm_delay: 0.2}

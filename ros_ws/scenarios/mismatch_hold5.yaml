# Issue 8: no fault, the plant's Rs = Rr x 2 for the whole run (observers and controller
# nominal), 5 rad/s held. Expected: no false alarm, stable, true flux within
# +-10 % of its reference after the build-up (LO and EKF). Generated from paper.yaml by
# imftc_bringup.robustness.mismatch_raw (scripts/robustness.sh --cases mismatch runs all factors).
scenario: {name: mismatch_hold5, duration: 8.0, Ts: 0.0002, n_sub: 2, seed: 1}
motor: {Rs: 1.275, Rr: 5.1498, Ls: 0.4991, Lr: 0.4331, Lm: 0.4331, J: 0.0035, p: 2, f_v: 0.0001}
parameter_change: {start: 0.0, end: 1000000000.0, Rs_factor: 2.0, Rr_factor: 2.0}
load: {model: vehicle}
reference:
  points:
  - [0.0, 0.0]
  - [0.5, 0.0]
  - [0.625, 5.0]
  - [8.0, 5.0]
  phi_ref: 0.8
  flux_rise_time: 0.3
  smoothing: 0.1
faults:
  sensor:
  - {type: noise, channel: a, start: 0.0, std: 0.02}
  - {type: noise, channel: b, start: 0.0, std: 0.02}
  - {type: noise, channel: c, start: 0.0, std: 0.02}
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

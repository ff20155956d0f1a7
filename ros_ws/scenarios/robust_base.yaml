# Base scenario of the robustness campaign (ros_ws/campaigns/robustness.yaml): 6 s, flux
# build-up, a speed profile (an axis of the campaign), the EV load, a current-sensor fault from
# 3 s (an axis), Rs and Rr scaled from 4 s to the end (an axis), seeded sensor noise (an axis).
# The FTC and the observers are configured as in paper.yaml since issue 8, except that the FTC
# is told no fault frequency (frequencies_hz: auto): resistance-factor adaptation, EKF cold
# start, detection armed after magnetisation, phase-sensor isolation by the zero sequence.
scenario: {name: robust_base, duration: 6.0, Ts: 2.0e-4, n_sub: 2, seed: 1}
motor: {Rs: 1.275, Rr: 5.1498, Ls: 0.4991, Lr: 0.4331, Lm: 0.4331, J: 0.0035, p: 2, f_v: 1.0e-4}
parameter_change: {start: 4.0, end: 6.0, Rs_factor: 1.5, Rr_factor: 1.5}
load: {model: vehicle}
reference:
  points: [[0.0, 0.0], [0.5, 0.0], [2.0, 100.0], [6.0, 100.0]]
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
      start: 3.0
      components:
        - {frequency_hz: 15.0, amplitude: 0.6, phase: 0.0}
        - {frequency_hz: 35.0, amplitude: 0.4, phase: 0.5}
observers:
  lo: {tau_p: 1.0e-3, gamma_r: 15.0}
  ekf:
    q_r: 1.0e-9
    p0: [1.0e-2, 1.0e-2, 1.0e-6, 1.0e-6, 1.0e-2]
    phi_min: 0.2
    q: [1.0e-5, 1.0e-5, 1.0e-8, 1.0e-8, 2.0e-3]
controller:
  mode: iolc
  iolc: {lambda_phi: 150.0, lambda_w: 40.0, Vdc: 540.0, integral: true, zoh_compensation: true}
ftc:
  enabled: true
  fault_class: sensor
  threshold: 0.3
  n_confirm: 5
  frequencies_hz: auto
  include_dc: true
  q: 1.0e-6
  r: 1.0
  gamma_r: 100.0
  arm_delay: 0.2
  zero_threshold: 0.1

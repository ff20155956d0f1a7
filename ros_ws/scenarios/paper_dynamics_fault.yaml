# Variant of paper.yaml: the same harmonic fault enters the current DYNAMICS (paper eq. 1, f_s)
#  - flux build-up 0 -> 0.8 Wb in 0.3 s at standstill, then a variable speed reference
#    (0 -> 100 rad/s, 100 -> 140 rad/s, 140 -> 80 rad/s, ramps of 40 rad/s^2),
#  - the EV longitudinal dynamics (eq. 12-18) as the load,
#  - a harmonic fault f_s in the current dynamics (eq. 1, two known frequencies) from t = 12 s,
#  - Rs and Rr +50 % between 14 s and 16 s (the controller and observers keep nominal values),
#  - seeded Gaussian noise on the three phase-current sensors for the whole run.
scenario:
  name: paper_dynamics_fault
  duration: 20.0
  Ts: 2.0e-4          # 5 kHz control period (Ts/2 check in docs/results.md)
  n_sub: 2            # RK4 sub-steps of the plant per period
  seed: 1
motor: {Rs: 1.275, Rr: 5.1498, Ls: 0.4991, Lr: 0.4331, Lm: 0.4331, J: 0.0035, p: 2, f_v: 1.0e-4}
parameter_change: {start: 14.0, end: 16.0, Rs_factor: 1.5, Rr_factor: 1.5}
load: {model: vehicle}
reference:
  points: [[0.0, 0.0], [0.5, 0.0], [3.0, 100.0], [6.0, 100.0], [7.0, 140.0], [9.0, 140.0],
           [10.5, 80.0], [20.0, 80.0]]
  phi_ref: 0.8
  flux_rise_time: 0.3
  smoothing: 0.1
faults:
  sensor:
    - {type: noise, channel: a, start: 0.0, std: 0.02}
    - {type: noise, channel: b, start: 0.0, std: 0.02}
    - {type: noise, channel: c, start: 0.0, std: 0.02}
  dynamics:
    # f_s in A/s: 300 A/s * sigma*Ls (0.066 H) ~ a 20 V disturbance in each current loop
    - start: 12.0
      components:
        - {frequency_hz: 15.0, amplitude: 300.0, phase: 0.0}
        - {frequency_hz: 35.0, amplitude: 200.0, phase: 0.5}
observers:
  # Proportional path of the LO speed law low-passed at tau_p = 1 ms (docstring of LOParams):
  # its noise then follows the noise density, not the sampling, so halving Ts keeps it.
  lo: {tau_p: 1.0e-3}
controller:
  mode: iolc
  iolc: {lambda_phi: 150.0, lambda_w: 40.0, Vdc: 540.0, integral: true, zoh_compensation: true}
ftc:
  enabled: true
  fault_class: dynamics
  threshold: 0.3
  n_confirm: 5
  frequencies_hz: [15.0, 35.0]
  # The paper's fault (eq. 7) is pure harmonics: no offset state. Measured: with it, the LO
  # diverges at q = 1e-6 (a DC disturbance sits at -25.5 Hz from the stator frequency in the
  # rotor-flux frame, inside the LO's speed-adaptation band); without it the LO is stable up
  # to q = 1e-5 at least.
  include_dc: false
  # phasor: the fault as the paper writes it (eq. 7, F_1 = A sin, F_2 = A cos): one rotating
  # phasor per tone shared by both channels, so the estimator has no mode at the tones'
  # opposite-sequence images (+15/+35 Hz, 10.5/9.5 Hz from the +25.5 Hz stator frequency at
  # 80 rad/s), where the observers' speed adaptation closed a slowly growing loop.
  phasor: true
  # q/r (docs/ftc.md). Per-channel estimator with offset: 1e-3 diverges, 1e-6 LO speed error
  # ~50 %, 1e-7 ~3 %. Phasor estimator without offset, plateau speed-est. RMSE LO / EKF:
  # 3e-7 2.03 / -, 1e-6 1.60 / 1.60 %, 3e-6 1.40 / 1.23 %, 1e-5 2.11 / 0.93 %.
  q: 3.0e-6
  r: 1.0

# The paper's comparison scenario (Roubache et al., section 6), ~20 s:
#  - flux build-up 0 -> 0.8 Wb in 0.3 s at standstill, then a variable speed reference
#    (0 -> 100 rad/s, 100 -> 140 rad/s, 140 -> 80 rad/s, ramps of 40 rad/s^2),
#  - the EV longitudinal dynamics (eq. 12-18) as the load,
#  - a harmonic current-SENSOR fault (eq. 6-7, two known frequencies) from t = 12 s,
#  - Rs and Rr +50 % between 14 s and 16 s (the controller and observers keep nominal values),
#  - seeded Gaussian noise on the three phase-current sensors for the whole run.
scenario:
  name: paper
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
    - type: harmonic
      channel: alpha_beta
      start: 12.0
      components:
        - {frequency_hz: 15.0, amplitude: 0.6, phase: 0.0}
        - {frequency_hz: 35.0, amplitude: 0.4, phase: 0.5}
observers:
  # Proportional path of the LO speed law low-passed at tau_p = 1 ms (docstring of LOParams):
  # its noise then follows the noise density, not the sampling, so halving Ts keeps it.
  # gamma_r: resistance-factor adaptation (Rs = Rr x kappa, Kubota et al. 1993; LOParams,
  # base.resistance_step, docs/ftc.md): 15 1/s. Without it Rs = Rr x 1.5-2 loses 10-50 % of
  # the true flux at standstill and through zero speed (issue 8).
  lo: {tau_p: 1.0e-3, gamma_r: 15.0}
  ekf:
    # Joint resistance estimation (EKFParams.q_r, docs/ftc.md): kappa (Rs = Rr x kappa) is a
    # sixth, random-walk state of the filter with 1e-9 per step. The dual law (gamma_r = 15,
    # beside the filter) stopped at kappa 0.88-0.92 for a plant at 0.7 (issue 8).
    q_r: 1.0e-9
    # Cold start at standstill with no flux: both are KNOWN (speed 0.1 rad/s, flux 1 mWb std).
    # The default p0 (flux 1 Wb, speed 32 rad/s std) let a resistance mismatch during the flux
    # build-up be read as speed: 90 rad/s estimate spike at Rs = Rr x 2 (issue 8).
    p0: [1.0e-2, 1.0e-2, 1.0e-6, 1.0e-6, 1.0e-2]
    # No speed correction below 0.2 Wb (a quarter of phi_ref): speed is unobservable at zero
    # flux (EKFParams.phi_min).
    phi_min: 0.2
    # Speed random walk sized to the scenario's mechanics (ramps of 40 rad/s^2 on the vehicle
    # load): q_omega = 2e-3 (0.045 rad/s per step = 5x the ramp acceleration) instead of the
    # bare-rotor default 5e-2. With 5e-2 the EKF's flux/speed loop is so wide at the 9.5/10.5 Hz
    # beat between the fault tones and the stator frequency that the current model it drives
    # reproduces the correction error (loop gain ~ -1 at 35 Hz): EKF-FTC grew slowly from ~17 s
    # and diverged at ~28 s on a 40 s run (docs/ftc.md).
    q: [1.0e-5, 1.0e-5, 1.0e-8, 1.0e-8, 2.0e-3]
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
  # Exosystem-estimator bandwidth (ftc.py FTCParams.q): q/r = 1e-6 keeps its gain at the stator
  # fundamental (25.5 Hz at 80 rad/s, 10 Hz from both fault tones) at 5 % (q = 1e-3: 77 %), so the
  # measurement correction carries the fault and not the observer's own model error (LO diverged).
  q: 1.0e-6
  r: 1.0
  # Resistance factor of the FTC's current model, adapted before detection (FTCParams.gamma_r):
  # Rs = Rr x 0.7-2 then leaves the residual below 0.25 A through zero speed (x2 nominal
  # model: ~1 A at standstill, false alarm).
  gamma_r: 100.0
  # Detection armed 0.2 s after the flux reference has settled (FTCParams.arm_delay): the
  # observers' cold-start convergence at standstill is not a fault.
  arm_delay: 0.2
  # Phase-sensor faults: zero sequence of the three sensors above 0.1 A for n_confirm samples
  # (sensor noise 0.02 A per phase -> 0.012 A rms zero sequence: 8.7 sigma), then isolation
  # over 5 ms and two-sensor operation (FTCParams.zero_threshold, docs/ftc.md).
  zero_threshold: 0.1

# Open-loop direct-on-line start: 311 V amplitude (220 V rms phase), 50 Hz, no load, no feedback.
# Checks the plant: final speed 157.08 rad/s (p = 2) and steady |phi_r| ~ 0.859 Wb.
scenario: {name: dol_start, duration: 2.0, Ts: 1.0e-4, n_sub: 2, seed: 1}
motor: {Rs: 1.275, Rr: 5.1498, Ls: 0.4991, Lr: 0.4331, Lm: 0.4331, J: 0.0035, p: 2, f_v: 1.0e-4}
load: {model: constant, torque: 0.0}
controller:
  mode: open_loop
  open_loop: {amplitude: 311.0, frequency_hz: 50.0}
ftc: {enabled: false}

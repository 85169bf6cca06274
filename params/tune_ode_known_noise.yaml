# Tuning scenario (issue 15): the E2 run of the ODE plant (report Fig. 4: circle v = 0.3 m/s,
# ω = 0.1 rad/s, Bézier start, the report's slip profiles) with sensor noise of a different known
# variance per channel, std (x, y, θ, ω_L, ω_R) = (0.005 m, 0.005 m, 0.002 rad, 0.02 rad/s,
# 0.02 rad/s), i.e. variances (2.5e-5, 2.5e-5, 4e-6, 4e-4, 4e-4), and a filter whose R is 100x
# too small. Q trusts the model where the ODE plant has no process noise (pose, wheel speeds:
# the plant integrates the same dynamics without noise) and lets the slips walk (1e-5).
# `slip-ukf-tune RUN params/tune_ode_known_noise.yaml --tune estimator.r_diag` should find R.
/**:
  ros__parameters:
    dt: 0.01
    duration: 100.0
    seed: 3
    wheel_radius: 0.0985
    wheel_separation: 0.2022
plant:
  ros__parameters:
    backend: ode
    initial_pose: [1.0, 1.0, 0.7853981633974483]
    slip_left:
      times: [0.0, 20.0, 20.0, 60.0, 90.0, 100.0]
      values: [0.0, 0.0, 0.2, 0.2, 0.0, 0.0]
    slip_right:
      times: [0.0, 10.0, 10.0, 50.0, 60.0, 100.0]
      values: [0.0, 0.0, 0.3, 0.3, 0.0, 0.0]
    measurement_noise_std: [0.005, 0.005, 0.002, 0.02, 0.02]
    effort_limit: 1.0e6
estimator:
  ros__parameters:
    alpha: 0.001
    q_diag: [1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-9, 1.0e-5, 1.0e-5]
    r_diag: [2.5e-7, 2.5e-7, 4.0e-8, 4.0e-6, 4.0e-6]
    x0: [1.0, 1.0, 0.7853981633974483, 0.0, 0.0, 0.0, 0.0]
controller:
  ros__parameters:
    k1: 1.0
    k2: 15.0
    k3: 1.0
    k4: 10.0
    k5: 10.0
trajectory:
  ros__parameters:
    shape: circle
    v: 0.3
    omega: 0.1
    ramp: bezier2
    ramp_time: 5.0
    initial_pose: [1.0, 1.0, 0.7853981633974483]

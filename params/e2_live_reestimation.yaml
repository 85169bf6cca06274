# Live re-estimation of a 30 s E2 run (README, "Looking at a run"): a fresh estimator node on the
# replayed measurements and torques of `slip-ukf-sim params/e2_ode_alpha0001_bezier.yaml
# --set duration=30 --out runs/e2`, with other estimator settings (α = 0.5, R = 1e-4·I) to compare
# against the recorded estimate. E2's file otherwise, with use_sim_time (the replay's /clock) and
# estimator.measurement_timeout 0 (a replay, not a robot: wait for every measurement instead of
# predicting alone after a timeout). `duration` must be the replayed run's.
/**:
  ros__parameters:
    dt: 0.01
    duration: 30.0
    use_sim_time: true
    seed: 1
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
    measurement_noise_std: [0.0031622776601683794, 0.0031622776601683794, 0.0031622776601683794, 0.0031622776601683794, 0.0031622776601683794]
    effort_limit: 1.0e6
estimator:
  ros__parameters:
    alpha: 0.5
    beta: 2.0
    kappa: 0.0
    q_diag: [1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5]
    r_diag: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    measurement_timeout: 0.0
    p0_diag: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    x0: [1.0, 1.0, 0.7853981633974483, 0.0, 0.0, 0.0, 0.0]
    x0_noise_std: [0.01, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
controller:
  ros__parameters:
    k1: 1.0
    k2: 15.0
    k3: 1.0
    k4: 10.0
    k5: 10.0
    law: report
    slip_compensation: estimate
trajectory:
  ros__parameters:
    shape: circle
    v: 0.3
    omega: 0.1
    ramp: bezier2
    ramp_time: 5.0
    initial_pose: [1.0, 1.0, 0.7853981633974483]

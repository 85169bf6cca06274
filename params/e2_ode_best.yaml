# E2 with the best settings shipped (README "The report's ODE study"): the plant, trajectory, gains, R, P0
# and α of e2_ode_alpha0001_bezier.yaml; only Q differs. The ODE plant's pose follows its model exactly, so
# the pose needs little process noise (1e-7 against the report's 1e-5: a slip step is then read as
# slip, not as a pose random walk), and the slip random walk is 3× the report's (3e-5) so that the
# estimate follows each step sooner.
/**:
  ros__parameters:
    dt: 0.01
    duration: 100.0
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
    alpha: 0.001
    beta: 2.0
    kappa: 0.0
    q_diag: [1.0e-7, 1.0e-7, 1.0e-7, 1.0e-5, 1.0e-5, 3.0e-5, 3.0e-5]
    r_diag: [1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5]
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

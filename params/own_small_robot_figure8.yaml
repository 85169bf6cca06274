# Our own scenario (issue 7): a smaller, lighter robot (r = 0.05 m, b = 0.30 m, 15 kg, 0.40 kg m²)
# on a figure-eight (peak 0.4 m/s, 40 s per figure) with a slip profile unlike the report's: both
# wheels slip together, then the right wheel alone ramps up while the left recovers.
/**:
  ros__parameters:
    dt: 0.01
    duration: 80.0
    seed: 3
    wheel_radius: 0.05
    wheel_separation: 0.30
    mass: 15.0
    yaw_inertia: 0.40
plant:
  ros__parameters:
    backend: ode
    initial_pose: [0.0, 0.0, 0.0]
    slip_left:
      times: [0.0, 15.0, 15.0, 45.0, 55.0, 80.0]
      values: [0.0, 0.0, 0.15, 0.15, 0.0, 0.0]
    slip_right:
      times: [0.0, 15.0, 15.0, 40.0, 60.0, 70.0, 70.0, 80.0]
      values: [0.0, 0.0, 0.15, 0.15, 0.4, 0.4, 0.0, 0.0]
    measurement_noise_std: [0.005, 0.005, 0.005, 0.01, 0.01]
    effort_limit: 1.0e6
estimator:
  ros__parameters:
    alpha: 0.001
    q_diag: [1.0e-6, 1.0e-6, 1.0e-6, 1.0e-4, 1.0e-4, 1.0e-5, 1.0e-5]
    r_diag: [2.5e-5, 2.5e-5, 2.5e-5, 1.0e-4, 1.0e-4]
    x0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
controller:
  ros__parameters:
    k1: 1.0
    k2: 15.0
    k3: 1.0
    k4: 10.0
    k5: 10.0
trajectory:
  ros__parameters:
    shape: figure8
    v: 0.4
    period: 40.0
    ramp: bezier3
    ramp_time: 4.0
    initial_pose: [0.0, 0.0, 0.0]

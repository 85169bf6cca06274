# E11 with the load model and its feed-forward (README "Load"): the plant, trajectory and gains of
# e11_creep_towing_circle.yaml; the filter also estimates the unknown load (a force F along the heading and a yaw
# moment M, random walks of 30 N/√s and 1 N m/√s) and the controller cancels it. With the load in
# the model, the wheel speeds' process noise is 100× smaller than E11's (1e-2 against 1): the
# torque-to-acceleration relation is what tells the load.
/**:
  ros__parameters:
    dt: 0.01
    duration: 60.0
    seed: 1
    wheel_radius: 0.0985
    wheel_separation: 0.4044
    mass: 62.758
    yaw_inertia: 1.64335
plant:
  ros__parameters:
    backend: pybullet
    contact_model: creep
    initial_pose: [0.0, 0.0, 0.0]
    mu: 1.0
    slip_compliance_longitudinal: 0.3
    tow_force: 80.0
    effort_limit: 6.0
    measurement_noise_std: [0.01, 0.01, 0.01, 0.01, 0.01]
estimator:
  ros__parameters:
    alpha: 0.001
    model: load
    q_diag: [1.0e-7, 1.0e-7, 1.0e-7, 1.0e-2, 1.0e-2, 1.0e-6, 1.0e-6]
    load_random_walk: [30.0, 1.0]
    load_std0: [50.0, 5.0]
    r_diag: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    x0: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    p0_diag: [1.0e-4, 1.0e-4, 1.0e-4, 1.0, 1.0, 1.0e-3, 1.0e-3]
    slip_bounds: [-0.5, 0.95]
controller:
  ros__parameters:
    k1: 1.0
    k2: 8.0
    k3: 2.0
    k4: 3.0
    k5: 3.0
    torque_limit: 6.0
    oracle_filter_tau: 0.5
    compensation_knee: 0.5
    slip_floor: -0.5
    load_compensation: true
trajectory:
  ros__parameters:
    shape: circle
    v: 0.5
    omega: 0.1
    ramp: bezier2
    ramp_time: 5.0
    initial_pose: [0.0, 0.0, 0.0]

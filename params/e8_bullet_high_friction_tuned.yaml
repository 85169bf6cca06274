# Our tuning of E8 (not the report's): the pose process noise is small (1e-7) and the wheel-speed process
# noise large (1e-3), because on a physical plant the dynamic model (no wheel inertia, no contact
# compliance) is the uncertain part, not the kinematics, and slip estimates are clamped to 0.5 in the
# controller (without the clamp, compensation spins the wheels ever faster at low friction).
# E8, high friction (report §4.2, Figs. 8-9: Gazebo's empty world, μ = 100, μ2 = 50): the PyBullet
# TIAGo-like plant, circle v = 0.8 m/s, ω = 0.2 rad/s with a step start, k = (1, 8, 2, 3, 3),
# α = 0.001, R = 1e-4·I (and the matching sensor noise, std 0.01), Q = 1e-5·I, 60 s.
# PyBullet clamps friction products to 10, so μ = 100 and μ = 10 are the same world (no slip).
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
    contact_model: coulomb  # rigid Coulomb, as the E8 rows were measured; E9–E11 and the creep rows: README
    initial_pose: [1.0, 1.0, 0.7853981633974483]
    mu: 100.0
    mu2: 50.0
    physics_rate: 1000.0
    effort_limit: 6.0
    measurement_noise_std: [0.01, 0.01, 0.01, 0.01, 0.01]
estimator:
  ros__parameters:
    alpha: 0.001
    q_diag: [1.0e-7, 1.0e-7, 1.0e-7, 1.0e-3, 1.0e-3, 1.0e-5, 1.0e-5]
    r_diag: [1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4, 1.0e-4]
    x0: [1.0, 1.0, 0.7853981633974483, 0.0, 0.0, 0.0, 0.0]
controller:
  ros__parameters:
    k1: 1.0
    k2: 8.0
    k3: 2.0
    k4: 3.0
    k5: 3.0
    torque_limit: 6.0
    slip_clamp: 0.5
trajectory:
  ros__parameters:
    shape: circle
    v: 0.8
    omega: 0.2
    ramp: none
    initial_pose: [1.0, 1.0, 0.7853981633974483]

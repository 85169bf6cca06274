# E8, low friction (report §4.2, Figs. 10-11: Gazebo μ = 2, μ2 = 1, reduced by 50 from the empty world).
# TIAGo-like plant, circle v = 0.8 m/s, ω = 0.2 rad/s with a step start, k = (1, 8, 2, 3, 3),
# α = 0.001, R = 1e-4·I (and the matching sensor noise, std 0.01), Q = 1e-5·I, 60 s.
# PyBullet contacts are rigid Coulomb: μ = 2 never saturates a 6 N·m wheel of this robot (traction limit
# μ ≈ 0.2 at the start-up torque), so the low-friction world here is μ = 0.15, μ2 = 0.075 (same 2:1 ratio).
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
    mu: 0.15
    mu2: 0.075
    physics_rate: 1000.0
    effort_limit: 6.0
    measurement_noise_std: [0.01, 0.01, 0.01, 0.01, 0.01]
estimator:
  ros__parameters:
    alpha: 0.001
    q_diag: [1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5, 1.0e-5]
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
    compensation_knee: 0.5  # core/compensation.py: cannot run away past the traction peak (ours, not the report's)
trajectory:
  ros__parameters:
    shape: circle
    v: 0.8
    omega: 0.2
    ramp: none
    initial_pose: [1.0, 1.0, 0.7853981633974483]

"""Plants standing in for the robot: the RK4 ODE plant and the PyBullet world."""

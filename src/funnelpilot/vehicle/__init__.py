"""The plant: attitude kinematics, the rigid body of eq. (1), its chain-of-integrators form (3), the rate loop.

Conventions, stated once: body frame FRD, world frame NED, ZYX Euler angles (roll phi, pitch theta, yaw psi) in
radians, body rates (p, q, r) in rad/s, quaternions (w, x, y, z). Vectors are component-first: shape (3,) for one
vehicle or (3, N) for a batch of N vehicles.
"""

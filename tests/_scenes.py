"""Small scene files shared by the CLI tests."""

# A fixed-fixed chain of 4 free masses (k = 4, m = 1): ω_max = 4 sin(4π/10), so the
# symplectic-Euler limit is 2/ω_max ≈ 0.526.
CHAIN = """\
dimension = 1

[particles]
mass = 1.0
positions = [0.0, 1.02, 1.97, 3.05, 3.98, 5.0]
velocities = [0.0, 0.01, -0.02, 0.0, 0.03, 0.0]
fixed = [0, 5]

[[forces]]
type = "springs"
name = "chain"
pairs = [[0, 1], [1, 2], [2, 3], [3, 4], [4, 5]]
k = 4.0
rest_length = 1.0

[integrator]
method = "symplectic_euler"
dt = 0.05
duration = 2.0
"""

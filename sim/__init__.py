"""The simulated spherical oscillator bench: physics model and instrument twins.

``sim`` holds the physics (Listing kinematics, restoring laws, the flexure design,
circular orbits, the driven dynamics) and the simulator twins that speak each
instrument's real protocol over its real transport. It knows nothing of ``sphbench``.
All quantities are SI: radians, seconds, metres, kilograms, newton metres.
"""

# The fast engine: Eq. (2) compiled into Taylor integrators (heyoka). Select: integrator=fast.
engine: heyoka
tol: 1.0e-12           # Taylor tolerance on the dimensionless state, in [1e-16, 1e-6]
max_steps: 5000000     # budget of Taylor steps per run; beyond it the run is recorded as failed

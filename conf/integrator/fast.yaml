# The fast engine: Eq. (2) compiled into Taylor integrators (heyoka), many runs at once in the
# CPU's SIMD lanes. Select: integrator=fast (default). integrator.engine=heyoka runs one at a time.
engine: heyoka_batch
tol: 1.0e-12           # Taylor tolerance on the dimensionless state, in [1e-16, 1e-6]
max_steps: 5000000     # budget of Taylor steps per run; beyond it the run is recorded as failed

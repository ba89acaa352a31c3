# The fast engine: Eq. (2) compiled once into a Taylor integrator (heyoka), tolerance 1e-12.
# Schemes without a compiled form fall back to the reference engine.
engine: heyoka
method: DOP853                 # used by the reference engine only
rtol: 1.0e-10                  # reference engine only
atol: 1.0e-12                  # reference engine only
max_rhs_evaluations: 5000000   # budget per run (RHS calls or Taylor steps); beyond it: failed

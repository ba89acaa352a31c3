# The reference engine: SciPy solve_ivp (select with integrator=reference).
engine: scipy
method: DOP853
rtol: 1.0e-10
atol: 1.0e-12
max_rhs_evaluations: 5000000   # budget per run; beyond it the run is recorded as failed

# The reference engine: SciPy solve_ivp. Select: integrator=reference.
engine: scipy
method: DOP853                 # DOP853 | RK45 | RK23 | Radau | BDF | LSODA
rtol: 1.0e-10                  # in [1e-14, 1e-6]
atol: 1.0e-12                  # in [1e-16, 1e-6]
max_rhs_evaluations: 5000000   # budget per run, at most 5e6 (it bounds memory); beyond it: failed

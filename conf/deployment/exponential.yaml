# Exponential deployment, Eqs. (17)-(18): l = l0 exp(c t). Give exactly one of rate_mps, c_over_n.
scheme: exponential
rate_mps: 10.0    # the uniform rate with the same deployment time (Eq. 18); c/n ~ 0.95 here
c_over_n: null    # or c/n directly (then set rate_mps: null)

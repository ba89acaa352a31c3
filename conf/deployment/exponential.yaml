# Exponential deployment, Eqs. (17)-(18).
scheme: exponential
rate_mps: 10.0    # nominal rate; c = b ln(l_max/l0)/(l_max - l0), c/n ~ 0.95 for the paper's case
c_over_n: null    # set to sweep c/n directly (overrides rate_mps)

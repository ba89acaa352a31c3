# Uniform deployment, Eq. (16).
scheme: uniform   # uniform | exponential | smooth | none
rate_mps: 10.0    # b; for exponential: the uniform rate with the same deployment time (Eq. 18)
c_over_n: null    # exponential only: set c/n directly instead of rate_mps

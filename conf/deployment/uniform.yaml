# Uniform deployment, Eq. (16): l = l0 + b t.
scheme: uniform   # uniform | exponential | smooth | none, or a registered plug-in
rate_mps: 10.0    # b, m/s

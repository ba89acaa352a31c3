# Smooth-step deployment: starts and stops at rest, l = l0 + (l_max - l0)(3u^2 - 2u^3), u = t/T.
scheme: smooth
rate_mps: 10.0    # nominal rate: T = (l_max - l0) / rate_mps; peak speed 1.5 rate_mps

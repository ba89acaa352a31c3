# No deployment: the tether is at full length from the start (Fig. 6).
scheme: none
rate_mps: 10.0    # ignored
c_over_n: null

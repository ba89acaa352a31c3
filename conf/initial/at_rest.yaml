# Initial attitude: the tether on the local vertical, at rest (the paper's alpha_0 = 0).
pitch_deg: 0.0    # alpha_0, positive along the orbital motion
roll_deg: 0.0     # gamma_0, out of the orbital plane; |roll| < 90
pitch_rate: 0.0   # alpha_0', units of the mean motion n
roll_rate: 0.0    # gamma_0', units of n

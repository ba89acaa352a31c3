# Table 1: no integration; released on the local vertical at perigee with a given pitch rate.
mode: prescribed
pitch_rate: 0.1         # pitch rate at release ...
rate_reference: local   # ... in units of the local orbital rate at perigee (local) or of n (mean)

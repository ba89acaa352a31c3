# Release at the first upward crossing of the local vertical after deployment (NOTES.md).
mode: simulate          # simulate | prescribed (Table 1: vertical at perigee, given pitch rate)
max_wait_orbits: 3.0    # give up (no_release/timeout) this many orbits after deployment
pitch_rate: 0.1         # prescribed mode: pitch rate at release ...
rate_reference: local   # ... in units of the local orbital rate at perigee (local) or of n (mean)

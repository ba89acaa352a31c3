# The flexible engine: an elastic, lumped-mass tether (docs/flexible.md), compiled with heyoka.
# Select: integrator=flexible, e.g. integrator=flexible integrator.EA_N=1e6 integrator.beads=4
engine: flexible
beads: null                  # beads at full length (null: 8, or from segment_length_km)
segment_length_km: null      # or the longest segment at full length, km (sets the beads)
EA_N: 500000.0               # axial stiffness EA, N
damping_ratio: 0.0           # of the axial bounce at full length, in [0, 1] (stiff to integrate)
gravity: tidal               # tidal (the rigid model's) | point | j2
inclination_deg: 0.0         # gravity=j2: the initial orbit's inclination to the equator, deg
perigee_argument_deg: 0.0    # gravity=j2: its argument of perigee from the ascending node, deg
initial_strain: static       # static (balancing the gravity gradient) | none (unstretched)
tol: 1.0e-10                 # Taylor tolerance on the dimensionless state, in [1e-16, 1e-6]
max_steps: 5000000           # budget of Taylor steps per run; beyond it the run is recorded as failed

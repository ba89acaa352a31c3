# @package _global_
# Fidelity: every rigid-tether conclusion checked against an elastic, flexible tether.
# Run: python -m pipeline +study=fidelity   (about 1.5 minutes of one core; the report's fidelity
#      section: data/reports/index.md; one case: python -m pipeline +study=single
#      integrator=flexible integrator.EA_N=1e6 integrator.beads=8 deployment.rate_mps=13.3033)
# Guide: docs/flexible.md, "The fidelity study".
# Each case is run with the rigid engine (integrator=fast) and with the flexible one
# (integrator=flexible, docs/flexible.md) for three tether stiffnesses spanning real materials
# for the paper's 500 kg, 100 km tether, EA = 1e5, 1e6 and 1e7 N, at 8 beads (the bead count
# docs/flexible.md finds converged; the last six cases check it with 16):
# - Fig. 5's peaks and valleys, k = 3..8, at initial roll 0 and 30 deg: the rates are the
#   extrema the fig5 study finds, the parabola vertices of its gain curves (the rows of
#   reports/fig5_extrema.csv, from python -m pipeline +study=fig5), the six consecutive ones
#   nearest sqrt(3) n l_max/(pi k) = 53.42/k m/s. At roll 30 deg each extremum sits at a lower
#   rate than at roll 0; they are paired in order (the k = 4 peak is at 13.3033 m/s at roll 0
#   and at 11.876 m/s at roll 30).
# - Table 1's orbits (the elliptic system, perigee radius 6818 km, e = 0 ... 0.5), deployed
#   uniformly at 10 m/s from perigee and released at the first upward vertical crossing, as
#   +study=elliptic's start at perigee (Table 1 itself prescribes the release state).
# The run count: (12 + 5) cases x 4 engines + 6 bead checks = 74 runs.
defaults:
  - override /deployment: uniform
study:
  name: fidelity
  sweep: {}
  cases:   # runs given case by case (not a product); the rigid run first (its engine named, so that
           # integrator=... given outside is refused, not applied to the baselines), then EA = 1e5, 1e6, 1e7
    # k = 3 valley, roll 0 deg
    - {deployment.rate_mps: 17.8225, initial.roll_deg: 0.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 17.8225, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 17.8225, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 17.8225, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 4 peak, roll 0 deg
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 5 valley, roll 0 deg
    - {deployment.rate_mps: 10.5225, initial.roll_deg: 0.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 10.5225, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 10.5225, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 10.5225, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 6 peak, roll 0 deg
    - {deployment.rate_mps: 8.8077, initial.roll_deg: 0.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 8.8077, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 8.8077, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 8.8077, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 7 valley, roll 0 deg
    - {deployment.rate_mps: 7.5076, initial.roll_deg: 0.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 7.5076, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 7.5076, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 7.5076, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 8 peak, roll 0 deg
    - {deployment.rate_mps: 6.6051, initial.roll_deg: 0.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 6.6051, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 6.6051, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 6.6051, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 3 valley, roll 30 deg
    - {deployment.rate_mps: 15.434, initial.roll_deg: 30.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 15.434, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 15.434, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 15.434, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 4 peak, roll 30 deg
    - {deployment.rate_mps: 11.876, initial.roll_deg: 30.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 11.876, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 11.876, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 11.876, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 5 valley, roll 30 deg
    - {deployment.rate_mps: 9.6049, initial.roll_deg: 30.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 9.6049, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 9.6049, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 9.6049, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 6 peak, roll 30 deg
    - {deployment.rate_mps: 8.1489, initial.roll_deg: 30.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 8.1489, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 8.1489, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 8.1489, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 7 valley, roll 30 deg
    - {deployment.rate_mps: 7.0122, initial.roll_deg: 30.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 7.0122, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 7.0122, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 7.0122, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # k = 8 peak, roll 30 deg
    - {deployment.rate_mps: 6.2506, initial.roll_deg: 30.0, integrator.engine: heyoka_batch}
    - {deployment.rate_mps: 6.2506, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 6.2506, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 6.2506, initial.roll_deg: 30.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # Table 1's orbit e = 0
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.0, deployment.rate_mps: 10.0, integrator.engine: heyoka_batch}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.0, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.0, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.0, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # Table 1's orbit e = 0.01
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.01, deployment.rate_mps: 10.0, integrator.engine: heyoka_batch}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.01, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.01, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.01, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # Table 1's orbit e = 0.05
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.05, deployment.rate_mps: 10.0, integrator.engine: heyoka_batch}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.05, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.05, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.05, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # Table 1's orbit e = 0.1
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.1, deployment.rate_mps: 10.0, integrator.engine: heyoka_batch}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.1, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.1, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.1, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # Table 1's orbit e = 0.5
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: heyoka_batch}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 8, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    # the bead count's check: twice the beads
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 16, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 16, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {deployment.rate_mps: 13.3033, initial.roll_deg: 0.0, integrator.engine: flexible, integrator.beads: 16, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 16, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+5}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 16, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+6}
    - {system.orbiter_mass_kg: 100000.0, system.payload_mass_kg: 500.0, orbit.perigee_radius_km: 6818.0, orbit.eccentricity: 0.5, deployment.rate_mps: 10.0, integrator.engine: flexible, integrator.beads: 16, integrator.tol: 1.0e-10, integrator.EA_N: 1.0e+7}
outputs:
  trajectories: false   # any run replays with its beads: python -m pipeline replay RUN_ID

# The paper's circular-orbit system (Numerical Results): a large payload on a 100 km tether.
orbiter_mass_kg: 86000.0   # m1, orbiter mass after full deployment
payload_mass_kg: 23100.0   # m2
tether_mass_kg: 500.0      # mt (0 = massless tether)
initial_length_m: 10.0     # l_t0
max_length_km: 100.0       # l_max

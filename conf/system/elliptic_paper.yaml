# The paper's elliptic-orbit system (Table 1); "l_max = 100 kg" in the text is 100 km.
orbiter_mass_kg: 100000.0
payload_mass_kg: 500.0
tether_mass_kg: 500.0
initial_length_m: 10.0
max_length_km: 100.0

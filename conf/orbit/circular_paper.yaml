# Circular orbit of radius 7516 km (the paper's circular case).
perigee_radius_km: 7516.0   # perigee radius from Earth's centre (= radius when e = 0)
eccentricity: 0.0           # in [0, 1)
true_anomaly_deg: 0.0       # where the run starts (0 = perigee)

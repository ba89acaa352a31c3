# Table 1: perigee radius 6818 km (printed "altitude": docs/model.md, Table 1); e is swept.
perigee_radius_km: 6818.0
eccentricity: 0.0
true_anomaly_deg: 0.0

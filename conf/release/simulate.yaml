# Release at the first upward crossing of the local vertical after deployment, with the
# payload above the orbiter (docs/model.md, "The release").
mode: simulate
max_wait_orbits: 3.0    # give up (no_release/timeout) this many orbits after deployment

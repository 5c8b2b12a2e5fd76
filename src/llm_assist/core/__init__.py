"""Foundation: units, geometry, paths, vehicle parameters and named array indices."""

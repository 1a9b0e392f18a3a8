"""A module as the robot holds it: manifest, parameters, loader, catalog, wiring."""

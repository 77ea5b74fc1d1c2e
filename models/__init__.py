"""The vehicle models medusa-sim ships, as package data: one folder per model (MJCF, scene,
vehicle file, README, LICENSE), found through :mod:`medusa_sim.resources`."""

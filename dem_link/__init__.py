"""The compact DEM of soft frictionless spheres and its link to the compaction model."""

"""Kinematic simulation: lunar terrain, robots, two-ray radio mesh, connectivity, allocation."""

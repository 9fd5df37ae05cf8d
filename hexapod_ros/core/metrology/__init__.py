"""Measurement: the laser tracker and its targets, point files, sphere and frame fits."""

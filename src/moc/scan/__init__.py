"""Scan procedures (basic, minimal) and the calibration they need."""

"""Sensor-data I/O: PLY point clouds, SCiO Lab CSV exports, SMM50 pickles."""

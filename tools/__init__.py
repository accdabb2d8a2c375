"""Offline tools on top of the companion and the plant: SITL runs, design math, log analysis."""

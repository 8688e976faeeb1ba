"""Numpy-only core shared by align2act, shield and mpc: it imports nothing else of the project."""

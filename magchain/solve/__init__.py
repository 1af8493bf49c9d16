"""Solvers: forward statics (IPOPT), stability, continuation; inverse planning; sweeps."""

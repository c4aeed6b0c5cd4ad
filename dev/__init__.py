"""Instructor and developer tools that never ship: the gate, the hostile suite, benchmarks, sweeps."""

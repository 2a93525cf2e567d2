"""Verification of the guarantee: verify, its runners and report, check-plant."""

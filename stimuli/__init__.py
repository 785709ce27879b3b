"""Test signals for disturbance studies (FMI-free)."""

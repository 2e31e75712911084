"""Command-line helpers of flap_force_control."""

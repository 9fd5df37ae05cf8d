"""The calibration (paper section 3): campaign plan, data, direct and indirect methods, validation."""

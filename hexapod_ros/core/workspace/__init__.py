"""The workspace (paper section 2.3-2.4): constant-orientation and maximum tilt workspace, inscribed sphere and cylinder."""

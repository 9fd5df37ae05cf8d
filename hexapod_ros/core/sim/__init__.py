"""The simulated cell: actuators, the joint driver, and a campaign simulated offline."""

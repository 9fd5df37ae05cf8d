"""The models of the machine: geometry, T&T orientation, kinematics, rigid transforms, the as-built and calibrated models."""

"""The cell's model in an outside motion controller: configurations written from a geometry or a
calibrated model (LinuxCNC: `linuxcnc_config`). No process control here; text and mathematics only."""

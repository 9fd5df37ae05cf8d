"""LinuxCNC as a running controller: start and stop it on a written configuration (`process`), talk to it
through its own Python modules (`linuxcnc`, `hal`, linked into the venv by `make setup`)."""

"""The project's errors: one family, a subclass per concern.

Every refusal the project makes on purpose (a bad file, a bad parameter, a bad request, a pose the
workspace does not hold, a campaign that cannot give a result, a damaged bag) is a `HexapodError`
whose message names the field and the value. Nodes catch the family and answer with its message;
anything else (a `TypeError`, an `IndexError`, ...) is a bug and surfaces in the log with its
traceback. The CLI maps the family to exit status 2 (bad input) or its own statuses.

    HexapodError
    ├── ConfigurationError     a configuration file or a node parameter
    │   └── GeometryError      a geometry (nominal, as-built, calibrated) that cannot be loaded or assembled
    ├── RequestError           a field of a request (service, action goal, stream line) out of its domain
    │   ├── AccessError        a console command without the right to it (token, read-only mode)
    │   └── BusyError          a motion command while another motion runs (one motion at a time)
    ├── PlanningError          a path that cannot be planned within the limits
    ├── WorkspaceError         a workspace computation asked for what it cannot give
    ├── CalibrationError       a campaign that cannot give a calibration result
    ├── MetrologyError         a measurement that cannot be used
    │   ├── PointFileError     a tracker point file or stream line
    │   ├── RegistrationError  the tracker station cannot be registered on the base nests
    │   └── SphereFitError     too few or degenerate points for a joint centre
    ├── BagError               a file that is no readable bag
    │   └── McapScanError      the MCAP framing itself is unreadable
    ├── CellError              the running cell did not do what was asked (not bad input: the CLI's exit 1)
    │   ├── ServiceUnanswered  a request with no answer within its time
    │   └── StepFailed         a calibration step that could not complete
    └── InternalError          an assumption of the project's own code about a library does not hold: a bug or an
        └── WireLayoutError    unsupported version, never a user's input (rclpy's serialisation is not the layout
                               nodes.wire assumes; the caller falls back to plain messages and logs why)
"""

from __future__ import annotations


class HexapodError(Exception):
    """Base of every error the project raises on purpose; the message is for the user."""


class ConfigurationError(HexapodError):
    """A configuration file or a node parameter is missing, malformed or out of range."""


class GeometryError(ConfigurationError):
    """A geometry cannot be loaded or cannot be assembled; the message names the file and the field."""


class RequestError(HexapodError):
    """A field of a request is out of its domain; the message names the field and the value."""


class AccessError(RequestError):
    """A command the operator console refuses to this client: no token, a wrong one, or read-only mode."""


class BusyError(RequestError):
    """A motion command refused because another motion of the cell is running (one motion at a time)."""


class PlanningError(HexapodError):
    """A path cannot be planned within the leg-space limits."""


class WorkspaceError(HexapodError):
    """A workspace computation was asked for something it cannot give."""


class CalibrationError(HexapodError):
    """The campaign cannot give this result; the message says which data is missing or bad."""


class MetrologyError(HexapodError):
    """A measurement or measurement file cannot be used."""


class PointFileError(MetrologyError):
    """A tracker point file or stream line is malformed; the message names the line and the column."""


class RegistrationError(MetrologyError):
    """Station registration failed; the message names the nest(s) and the residuals."""


class SphereFitError(MetrologyError):
    """Too few or degenerate points to fit a sphere (a joint centre)."""


class BagError(HexapodError):
    """A path that is no readable bag, or a bag without what is asked of it."""


class McapScanError(BagError):
    """The MCAP framing (magic, record lengths) cannot be read."""


class CellError(HexapodError):
    """The running cell did not do what was asked: a service that did not answer, a step that failed. Not bad
    input: the CLI exits 1 for it (2 is bad input)."""


class ServiceUnanswered(CellError):
    """A request that got no answer within its time (after the retries an idempotent one is allowed)."""


class StepFailed(CellError):
    """A calibration step that could not complete; the message says why (the step's event says it too)."""


class InternalError(HexapodError):
    """An assumption of the project's code about a library does not hold (a bug, or a version it does not support):
    never the user's input; whoever catches it logs it with its reason."""


class WireLayoutError(InternalError):
    """rclpy's serialisation of a message does not have the layout nodes.wire assumes."""

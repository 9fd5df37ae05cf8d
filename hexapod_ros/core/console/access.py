"""Who may command the cell through the operator console.

Bound to the loopback interface (the default), the console serves the users of this machine: every
command is allowed (no token) unless the console is read-only. Bound to any other address, every
command that moves or changes the machine needs the console's token (compared in constant time);
reading (state, signals, CSV) stays open to anyone who reaches the port. Read-only mode refuses
every command whatever the token.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
import stat
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from hexapod_ros.core.errors import AccessError, ConfigurationError


def is_loopback(host: str) -> bool:
    """True for a loopback address or 'localhost'; False for every other address (0.0.0.0 and :: too)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip().strip("[]")).is_loopback
    except ValueError:
        raise ConfigurationError(f"host must be an IP address or 'localhost', got '{host}'") from None


@dataclass(frozen=True)
class AccessPolicy:
    host: str
    token: str
    read_only: bool

    @staticmethod
    def make(host: str, token: str, read_only: bool) -> AccessPolicy:
        """The policy of a console bound to `host`; off loopback without a token, one is drawn (log it)."""
        local = is_loopback(host)
        if not local and not token:
            token = secrets.token_urlsafe(18)
        if token and len(token) < 12:
            raise ConfigurationError(f"token must be at least 12 characters, got {len(token)}")
        return AccessPolicy(host, token, read_only)

    @cached_property
    def needs_token(self) -> bool:  # asked at every snapshot
        return not is_loopback(self.host)

    def check_command(self, command: str, presented: str | None) -> None:
        """AccessError unless this client may run `command`."""
        if self.read_only:
            raise AccessError(f"'{command}' refused: the console is read-only")
        if self.needs_token:
            if not presented:
                raise AccessError(f"'{command}' refused: the console is bound to {self.host}, every command "
                                  "needs its token (header X-Hexapod-Token)")
            if not hmac.compare_digest(presented.encode(), self.token.encode()):
                raise AccessError(f"'{command}' refused: wrong token")


def default_token_path(node_name: str) -> Path:
    """$ROS_HOME/hexapod_ros/<node>.token ($ROS_HOME defaults to ~/.ros)."""
    home = os.environ.get("ROS_HOME") or os.path.join(os.path.expanduser("~"), ".ros")
    return Path(home) / "hexapod_ros" / f"{node_name}.token"


def read_or_draw_token(path: str | Path) -> str:
    """The token kept in `path` (a regular file only its owner may read), or a new one drawn into it
    (created 0600) when the file is absent. The token never goes anywhere else: not to a log, not to a
    parameter, not to the bus."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        pass
    else:
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_urlsafe(18) + "\n")
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise ConfigurationError(f"token_file '{p}': cannot read it ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ConfigurationError(f"token_file '{p}' is not a regular file")
        if st.st_mode & 0o077:
            raise ConfigurationError(f"token_file '{p}' has mode {stat.S_IMODE(st.st_mode):04o}: others may read the "
                                     "token; make it 0600 (chmod 600)")
        token = os.read(fd, 4096).decode("utf-8", errors="replace").strip()
    finally:
        os.close(fd)
    if len(token) < 12:
        raise ConfigurationError(f"token_file '{p}' holds a token of {len(token)} characters; at least 12 are needed")
    return token

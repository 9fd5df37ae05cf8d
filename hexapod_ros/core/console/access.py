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
import secrets
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from hexapod_ros.core.config_file import create_private_file, private_dir, read_private_text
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
    """private_dir()/<node>.token."""
    return private_dir() / f"{node_name}.token"


def read_or_draw_token(path: str | Path) -> str:
    """The token kept in `path` (a regular file only its owner may read), or a new one drawn into it
    (created 0600) when the file is absent. The token never goes anywhere else: not to a log, not to a
    parameter, not to the bus."""
    create_private_file(path, secrets.token_urlsafe(18) + "\n")
    token = read_private_text(path, "token_file")
    if len(token) < 12:
        raise ConfigurationError(f"token_file '{path}' holds a token of {len(token)} characters; at least 12 are "
                                 "needed")
    return token

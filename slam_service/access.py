"""Who is asking: the API keys (``tenant:secret`` pairs) and the tenant a secret is.

A tenant may hold several secrets at once, so that a secret can be rotated
without orphaning its sessions. Secrets are compared in constant time, and
every one of them is compared, so that the time taken says nothing about which
secret, or how much of one, was right. Messages never repeat a secret.
"""

from __future__ import annotations

import hmac
import ipaddress
import socket
from dataclasses import dataclass

from .errors import Unauthorized

OPEN = ""  # the tenant of every request while no key is configured


class BadKeys(ValueError):
    """SLAM_API_KEYS cannot be read; the message says which entry, never its secret."""


@dataclass(frozen=True)
class Keys:
    pairs: tuple[tuple[str, bytes], ...] = ()  # (tenant, secret)

    def __repr__(self) -> str:
        return f"Keys({len(self.pairs)} secrets)"  # never the secrets, whoever prints it

    @classmethod
    def parse(cls, text: str) -> Keys:
        """``"alice:s1,alice:s2,bob:s3"``; blanks around entries are ignored."""
        pairs: list[tuple[str, bytes]] = []
        entries = [entry.strip() for entry in text.split(",")]
        for number, entry in enumerate(filter(None, entries), 1):
            tenant, colon, secret = entry.partition(":")
            if not colon or not tenant.strip() or not secret:
                raise BadKeys(f"entry {number} must be tenant:secret with neither empty")
            if any(hmac.compare_digest(secret.encode(), known) for _, known in pairs):
                raise BadKeys(f"entry {number} repeats a secret already given")
            pairs.append((tenant.strip(), secret.encode()))
        if not pairs:  # set, but to blanks: a typo must not open the service to everyone
            raise BadKeys("is set but holds no tenant:secret entry; unset it to run without keys")
        return cls(tuple(pairs))

    @property
    def open(self) -> bool:
        return not self.pairs

    @property
    def tenants(self) -> set[str]:
        return {tenant for tenant, _ in self.pairs}

    def tenant(self, authorization: str | None) -> str:
        """The tenant of an ``Authorization`` header's bearer secret, or Unauthorized."""
        if self.open:
            return OPEN
        scheme, _, secret = (authorization or "").strip().partition(" ")
        if scheme.lower() != "bearer" or not secret.strip():
            raise Unauthorized("send an API key as 'Authorization: Bearer <key>'")
        given = secret.strip().encode()
        found = None
        for tenant, known in self.pairs:
            if hmac.compare_digest(given, known) and found is None:
                found = tenant
        if found is None:
            raise Unauthorized("the API key is not accepted")
        return found


def is_loopback(host: str) -> bool:
    """True if every address ``host`` names is a loopback one (127.0.0.0/8, ::1)."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)
    except OSError:
        return False
    return all(ipaddress.ip_address(str(info[4][0]).split("%")[0]).is_loopback for info in infos)

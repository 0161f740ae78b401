"""A ROS_DOMAIN_ID no other test on this machine holds, by a lock file per domain.

Tests in parallel processes (pytest -n) each take a free domain; the lock goes with the
process, so a killed run frees its domain too.
"""
from __future__ import annotations

import fcntl
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

# Fast DDS maps a domain to UDP ports 7400 + 250 * id: ids up to 232 are valid. The low
# ones stay free for whatever runs outside the tests.
DOMAINS = range(100, 233)
LOCKS = Path(tempfile.gettempdir()) / 'piezo_ros_domains'


@dataclass
class DomainLease:
    """A domain id, held until `release`."""

    domain_id: int
    _fd: int

    @classmethod
    def acquire(cls) -> DomainLease:
        """The first free domain, starting at one that depends on the process.

        Raises:
            RuntimeError: If every domain is held.
        """
        LOCKS.mkdir(exist_ok=True)
        start = os.getpid() % len(DOMAINS)
        for i in range(len(DOMAINS)):
            domain = DOMAINS[(start + i) % len(DOMAINS)]
            fd = os.open(LOCKS / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            return cls(domain, fd)
        raise RuntimeError(f'every ROS domain in {DOMAINS.start}..{DOMAINS.stop - 1} is held '
                           f'by another test (locks in {LOCKS})')

    def release(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1

"""A throwaway PostgreSQL server for the store's contract suite, from the system's packages.

Used when ROBOAUX_TEST_PG_URL is not set: ``initdb`` a cluster in a temporary folder, start it on
127.0.0.1 (a free port; its socket in that folder), and stop and delete it at the end of the
session. initdb refuses to run as root, so under root the server runs as the ``postgres`` user
(Debian's packages create it). Nothing listens beyond loopback.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

DRIVER_URL = "postgresql+psycopg://postgres@127.0.0.1:{port}/postgres"
PG_ENV = "ROBOAUX_TEST_PG_URL"


def serve() -> Iterator[str]:
    """A session's PostgreSQL URL: ROBOAUX_TEST_PG_URL, else a server started here and stopped
    when the generator closes (a pytest fixture's body; skipped, saying why, where none can be)."""
    import pytest

    url = os.environ.get(PG_ENV)
    if url:
        yield url
        return
    why = available()
    if why is not None:
        pytest.skip(f"PostgreSQL: {why}; set {PG_ENV} to test against a server")
    server = Server()
    try:
        url = server.start()
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        server.stop()
        pytest.skip(f"PostgreSQL: could not start a local server: {exc}")
    try:
        yield url
    finally:
        server.stop()


def pg_bin() -> Path | None:
    """The folder holding initdb and pg_ctl: on PATH, else Debian's /usr/lib/postgresql/N/bin."""
    found = shutil.which("pg_ctl")
    if found and shutil.which("initdb"):
        return Path(os.path.realpath(found)).parent
    for cand in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True):
        if (Path(cand) / "initdb").exists() and (Path(cand) / "pg_ctl").exists():
            return Path(cand)
    return None


def available() -> str | None:
    """Why a server cannot be started here, or None when it can."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return "the psycopg driver is not installed"
    if pg_bin() is None:
        return "no PostgreSQL server binaries (initdb, pg_ctl)"
    if os.geteuid() == 0:
        try:
            pwd.getpwnam("postgres")
        except KeyError:
            return "running as root and there is no postgres user to run the server"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    def __init__(self) -> None:
        bindir = pg_bin()
        assert bindir is not None
        self.bin = bindir
        self.root = Path(tempfile.mkdtemp(prefix="roboaux-pg-"))
        self.data = self.root / "data"
        self.port = _free_port()
        self.user = "postgres" if os.geteuid() == 0 else None
        if self.user is not None:
            pw = pwd.getpwnam(self.user)
            os.chown(self.root, pw.pw_uid, pw.pw_gid)
        self.url = DRIVER_URL.format(port=self.port)

    def _run(self, *args: str) -> None:
        cmd = [str(a) for a in args]
        if self.user is not None:
            cmd = ["runuser", "-u", self.user, "--", *cmd]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=self.root)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed ({res.returncode}): {res.stderr.strip()[-800:]}")

    def start(self) -> str:
        self._run(
            self.bin / "initdb", "-D", self.data, "-U", "postgres", "--auth=trust", "-E", "UTF8", "--no-sync"
        )
        opts = f"-c listen_addresses=127.0.0.1 -p {self.port} -k {self.root} -c fsync=off"
        self._run(
            self.bin / "pg_ctl",
            "-D",
            self.data,
            "-o",
            opts,
            "-l",
            self.root / "log.txt",
            "-w",
            "-t",
            "60",
            "start",
        )
        return self.url

    def stop(self) -> None:
        """Stop the server if it runs (a failed start leaves none) and delete its folder."""
        try:
            if (self.data / "postmaster.pid").exists():
                self._run(self.bin / "pg_ctl", "-D", self.data, "-m", "immediate", "-w", "stop")
        finally:
            shutil.rmtree(self.root, ignore_errors=True)

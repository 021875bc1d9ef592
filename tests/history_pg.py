"""A throw-away PostgreSQL server for the history's tests: ``initdb`` of a temporary cluster,
started on loopback only (127.0.0.1, a free port, its socket in the cluster's folder), as an
unprivileged user when the tests run as root (PostgreSQL refuses to run as root), stopped and
removed at the end. Where it cannot start, :func:`start` says why (the tests then skip with it)."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path


def _bindir() -> Path | None:
    """Where initdb, pg_ctl and postgres are: PATH, /usr/local/bin, the distribution's folders."""
    cands = []
    w = shutil.which("initdb")
    if w:
        cands.append(Path(w).parent)
    cands.append(Path("/usr/local/bin"))
    cands += [Path(p) for p in sorted(glob.glob("/usr/lib/postgresql/*/bin"), reverse=True)]
    for d in cands:
        if all((d / x).is_file() and os.access(d / x, os.X_OK) for x in ("initdb", "pg_ctl", "postgres")):
            return d
    return None


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class PgServer:
    root: Path
    port: int
    bindir: Path
    runas: list[str]

    @property
    def url(self) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/postgres"

    def database(self, name: str) -> str:
        """A fresh database ``name`` (dropped first if it exists); its URL."""
        import psycopg

        with psycopg.connect(self.url, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}"')
            conn.execute(f'CREATE DATABASE "{name}"')
        return f"postgresql://postgres@127.0.0.1:{self.port}/{name}"

    def stop(self) -> None:
        subprocess.run(
            [*self.runas, str(self.bindir / "pg_ctl"), "-D", str(self.root / "data"), "-m", "immediate", "stop"],
            capture_output=True,
            timeout=120,
        )
        shutil.rmtree(self.root, ignore_errors=True)


def start() -> tuple[PgServer | None, str]:
    """(the server, "") or (None, why it could not start)."""
    try:
        import psycopg  # noqa: F401
    except ImportError:
        return None, "psycopg is not installed (pip install 'sinsbench[postgres]')"
    bindir = _bindir()
    if bindir is None:
        return None, "no PostgreSQL server (initdb, pg_ctl, postgres) on PATH, /usr/local/bin or /usr/lib/postgresql"
    root = Path(tempfile.mkdtemp(prefix="sinsbench-pg-"))
    runas: list[str] = []
    if os.geteuid() == 0:  # postgres refuses root: run it as nobody
        runuser = shutil.which("runuser")
        if runuser is None:
            shutil.rmtree(root, ignore_errors=True)
            return None, "running as root and there is no runuser to start PostgreSQL as an unprivileged user"
        runas = [runuser, "-u", "nobody", "--"]
        os.chown(root, *_nobody())
    log = root / "server.log"
    try:
        p = subprocess.run(
            [*runas, str(bindir / "initdb"), "-D", str(root / "data"), "-A", "trust", "-U", "postgres",
             "-E", "UTF8", "--no-sync"],
            capture_output=True, text=True, timeout=300,
        )
        if p.returncode != 0:
            shutil.rmtree(root, ignore_errors=True)
            return None, f"initdb failed: {(p.stderr or p.stdout).strip().splitlines()[-1:]}"
        for _ in range(5):  # a free port can be taken by another process before the server binds it
            port = _free_port()
            opts = f"-c listen_addresses=127.0.0.1 -p {port} -k {root} -c fsync=off -c max_connections=50"
            p = subprocess.run(
                [*runas, str(bindir / "pg_ctl"), "-D", str(root / "data"), "-l", str(log), "-w", "-t", "120",
                 "-o", opts, "start"],
                capture_output=True, text=True, timeout=300,
            )
            if p.returncode == 0:
                server = PgServer(root, port, bindir, runas)
                if _ready(server):
                    return server, ""
                server.stop()
                return None, "PostgreSQL started but does not accept connections"
        why = log.read_text(errors="replace").strip().splitlines()[-1:] if log.exists() else p.stderr
        shutil.rmtree(root, ignore_errors=True)
        return None, f"pg_ctl start failed: {why}"
    except (OSError, subprocess.SubprocessError) as exc:
        shutil.rmtree(root, ignore_errors=True)
        return None, f"PostgreSQL could not start: {exc}"


def _nobody() -> tuple[int, int]:
    import pwd

    pw = pwd.getpwnam("nobody")
    return pw.pw_uid, pw.pw_gid


def _ready(server: PgServer) -> bool:
    """Whether the server accepts connections. ``pg_ctl -w`` has waited for the start; while
    ``pg_isready`` answers that the server is still starting (exit 1) it is asked again, under the
    tests' hang guard; then one connection."""
    import psycopg

    from tests.conftest import wait_until

    isready = server.bindir / "pg_isready"
    tool = str(isready) if isready.is_file() else shutil.which("pg_isready")
    if tool is not None:
        answer: list[int] = []

        def settled() -> bool:  # 0: accepting, 1: starting (ask again), 2: no answer, 3: no attempt
            p = subprocess.run(
                [tool, "-h", "127.0.0.1", "-p", str(server.port), "-U", "postgres", "-t", "10"],
                capture_output=True,
                timeout=60,
            )
            answer.append(p.returncode)
            return p.returncode != 1

        try:
            wait_until(settled, what="PostgreSQL to finish starting")
        except AssertionError:
            return False
        if answer[-1] != 0:
            return False
    try:
        with psycopg.connect(server.url, connect_timeout=30):
            return True
    except psycopg.OperationalError:
        return False

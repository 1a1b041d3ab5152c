"""Real processes for the tests: a coordinator on 127.0.0.1:0 and its workers.

The ``flapfarm`` binary is ``$FLAPFARM_BIN`` (the Rust test that runs this suite sets
it to the freshly built binary), else ``flapfarm`` on ``PATH``. Every process is killed
when its ``with`` block (or the fixture owning it) ends, so a failing test leaves no
orphans.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, List, Optional

READY = "flapfarm coordinator listening on "
REPO = Path(__file__).resolve().parents[2]


def flapfarm_bin() -> str:
    """The flapfarm binary to test, or a clear error."""
    path = os.environ.get("FLAPFARM_BIN") or shutil.which("flapfarm")
    if not path:
        raise RuntimeError(
            "no flapfarm binary: set FLAPFARM_BIN (cargo test -p flapfarm-tests --test python does)"
        )
    return path


class Proc:
    """A child process whose stderr is kept for failure messages."""

    def __init__(self, args: List[str], name: str, env: Optional[dict] = None) -> None:
        self.name = name
        self.stderr: List[str] = []
        self.popen = subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, **(env or {})},
        )
        self._drain(self.popen.stderr, self.stderr)

    @staticmethod
    def _drain(stream: Optional[IO[str]], into: List[str]) -> None:
        def run() -> None:
            assert stream is not None
            for line in stream:
                into.append(line)
                del into[:-200]

        threading.Thread(target=run, daemon=True).start()

    def tail(self) -> str:
        return "".join(self.stderr[-30:])

    def kill(self) -> None:
        """SIGKILL: the process gets no chance to drain."""
        if self.popen.poll() is None:
            self.popen.kill()
        self.popen.wait(timeout=30)

    def terminate(self, timeout_s: float = 30.0) -> int:
        """SIGTERM and wait; the exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGTERM)
        return self.popen.wait(timeout=timeout_s)

    def __enter__(self) -> "Proc":
        return self

    def __exit__(self, *exc: object) -> None:
        self.kill()


class Coordinator(Proc):
    """``flapfarm coordinator`` on a free loopback port with its own SQLite store."""

    def __init__(self, db: Path, extra: Optional[List[str]] = None, timeout_s: float = 60.0) -> None:
        # No checked jobs: an external problem served by one worker cannot be checked
        # (the coordinator does not compute external problems; docs/security.md).
        args = [flapfarm_bin(), "coordinator", "--listen", "127.0.0.1:0", "--db", str(db),
                "--verify-sample", "0"]
        super().__init__(args + (extra or []), "coordinator")
        self.addr = self._ready(timeout_s)

    def _ready(self, timeout_s: float) -> str:
        assert self.popen.stdout is not None
        result: List[str] = []
        reader = threading.Thread(target=lambda: result.append(self.popen.stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout_s)
        line = result[0] if result else ""
        if not line.startswith(READY):
            self.kill()
            raise RuntimeError(f"the coordinator did not announce itself: {line!r}\n{self.tail()}")
        return line[len(READY):].strip()

    @property
    def url(self) -> str:
        return f"http://{self.addr}"


def rust_worker(url: str, name: str, capacity: int = 1) -> Proc:
    """A ``flapfarm worker`` dialling ``url``."""
    args = [flapfarm_bin(), "worker", "--coordinator", url, "--capacity", str(capacity), "--name", name]
    return Proc(args, name)


def python_worker(script: Path, url: str, name: str, *extra: str) -> Proc:
    """A Python worker script run as its own process: ``script URL --name NAME ...``."""
    return Proc([sys.executable, str(script), url, "--name", name, *extra], name)


def wait_until(predicate, timeout_s: float, what: str, interval_s: float = 0.05):  # noqa: ANN001
    """Poll ``predicate`` until it returns a true value (returned), or fail naming ``what``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")

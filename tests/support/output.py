"""A child process's output, read line by line in the background, so a test waits with a deadline.

Reading a pipe in the test's own thread (``for line in proc.stdout``) blocks forever if the child
hangs without printing; here daemon threads drain stdout and stderr (so neither pipe fills up
either) and ``wait_for`` gives up after its timeout with what the child said so far.
"""

from __future__ import annotations

import subprocess
import threading
import time
from typing import IO


class Output:
    """Collects the lines of ``proc``'s piped stdout and stderr; use as a context manager."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: dict[str, list[str]] = {"stdout": [], "stderr": []}
        self._eof: set[str] = set()
        self._cond = threading.Condition()
        self._threads = [
            threading.Thread(target=self._pump, args=(name, stream), daemon=True)
            for name, stream in (("stdout", proc.stdout), ("stderr", proc.stderr))
            if stream is not None
        ]
        for thread in self._threads:
            thread.start()

    def _pump(self, name: str, stream: IO[str]) -> None:
        for line in stream:
            with self._cond:
                self.lines[name].append(line)
                self._cond.notify_all()
        with self._cond:
            self._eof.add(name)
            self._cond.notify_all()

    def text(self, stream: str = "stdout") -> str:
        with self._cond:
            return "".join(self.lines[stream])

    def wait_for(self, needle: str, timeout: float, stream: str = "stdout") -> str:
        """The first line of ``stream`` holding ``needle``; AssertionError after ``timeout`` s
        or as soon as the stream ends without it."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines[stream]:
                    if needle in line:
                        return line
                left = deadline - time.monotonic()
                if stream in self._eof or left <= 0:
                    said = "".join(self.lines[stream])[-2000:]
                    why = "it ended" if stream in self._eof else f"{timeout:g} s"
                    raise AssertionError(f"no {needle!r} on the child's {stream} ({why}):\n{said}")
                self._cond.wait(min(left, 0.5))

    def finish(self, timeout: float) -> tuple[str, str]:
        """Wait for the child to exit (killed after ``timeout`` s: AssertionError); its output."""
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"the child did not exit within {timeout:g} s") from None
        for thread in self._threads:
            thread.join(timeout)
        return self.text("stdout"), self.text("stderr")

    def kill(self) -> None:
        """Kill the child if it still runs and reap it."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def __enter__(self) -> Output:
        return self

    def __exit__(self, *exc: object) -> None:
        self.kill()
        for thread in self._threads:
            thread.join(5.0)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()

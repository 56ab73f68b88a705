"""A renderer in a process of its own, asked for one thing at a time: JSON requests a line each
on its stdin, answers on its stdout as lines ``@@ {json}`` (whatever else it prints is passed
over), its stderr kept in a file for the message when it fails. The peers' section and the
speed section run their renderers this way, so that renderers take turns and each process's
time and memory are its own."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
from pathlib import Path


class ProcessFailed(RuntimeError):
    """The process did not answer in time, or ended (the last lines of its stderr say why)."""


class JsonLinesProcess:
    def __init__(self, argv: list[str], work: Path, name: str, timeout_s: float, env: dict[str, str] | None = None):
        """Starts ``python argv...`` and waits for its first answer (that it is ready)."""
        self.timeout_s = timeout_s
        self.stderr_path = work / f"{name}.stderr"
        self._stderr = open(self.stderr_path, "w")
        self.proc = subprocess.Popen([sys.executable, *argv], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self._stderr, text=True, env={**os.environ, **(env or {})})
        self._lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()
        try:
            self.ask(None)
        except ProcessFailed:
            self.close()
            raise

    def _pump(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("@@ "):
                self._lines.put(json.loads(line[3:]))
        self._lines.put(None)  # the process ended

    def ask(self, request: dict | None) -> dict:
        """Its answer to ``request`` (None: the next answer, unasked)."""
        if request is not None:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
        try:
            answer = self._lines.get(timeout=self.timeout_s)
        except queue.Empty:
            raise ProcessFailed(f"no answer in {self.timeout_s:g} s") from None
        if answer is None:
            self.proc.wait()
            tail = [line for line in self.stderr_path.read_text().splitlines() if line.strip()][-3:]
            raise ProcessFailed(f"exit code {self.proc.returncode}: " + " | ".join(tail))
        return answer

    def finish(self) -> dict:
        """Its last answer (to ``{"finish": true}``), then the process ended."""
        try:
            return self.ask({"finish": True})
        finally:
            self.close()

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        self._stderr.close()

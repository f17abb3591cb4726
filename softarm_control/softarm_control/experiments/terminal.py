"""The terminal of an experiment: a progress bar on its own last line, every other line above it.

While a run is under way, lines reach stderr from many writers of this process: the bringup's
"started ..." lines, rclpy's log lines of the runner's own node (written by rcutils, in C, to
file descriptor 2), Python warnings. Written as they come, they land inside the bar's line. So
:class:`ProgressLine` points file descriptor 2 at a pipe for the duration; a thread reads it and
writes each whole line above the bar (``tqdm.write``), and the bar itself draws on the real
stderr. ``write`` is for the runner's own lines (stdout by default).
"""
from __future__ import annotations

import os
import sys
import threading
from typing import TextIO


class ProgressLine:
    """A ``tqdm`` bar whose line nothing else writes into (see the module docstring).

    Use as a context manager; with ``enabled`` False nothing is redirected and no bar is drawn.
    """

    def __init__(self, total: int, desc: str, unit: str = 'trial', enabled: bool = True) -> None:
        self.total, self.desc, self.unit, self.enabled = total, desc, unit, enabled
        self.bar = None
        self._saved_fd: int | None = None
        self._tty: TextIO | None = None
        self._reader: threading.Thread | None = None

    def __enter__(self) -> 'ProgressLine':
        from tqdm import tqdm

        if not self.enabled:
            self.bar = tqdm(total=self.total, disable=True)
            return self
        sys.stderr.flush()
        self._saved_fd = os.dup(2)
        self._tty = os.fdopen(os.dup(self._saved_fd), 'w', buffering=1, encoding='utf-8', errors='replace')
        read_fd, write_fd = os.pipe()
        os.dup2(write_fd, 2)
        os.close(write_fd)
        self.bar = tqdm(total=self.total, desc=self.desc, unit=self.unit, file=self._tty, dynamic_ncols=True)
        self._reader = threading.Thread(target=self._forward, args=(read_fd,), name='stderr-above-bar',
                                        daemon=True)
        self._reader.start()
        return self

    def _forward(self, read_fd: int) -> None:
        from tqdm import tqdm

        pending = b''
        with os.fdopen(read_fd, 'rb', buffering=0) as pipe:
            while True:
                chunk = pipe.read(65536)
                if not chunk:
                    break
                pending += chunk
                *lines, pending = pending.split(b'\n')
                for line in lines:
                    tqdm.write(line.decode('utf-8', 'replace'), file=self._tty)
        if pending:
            tqdm.write(pending.decode('utf-8', 'replace'), file=self._tty)

    def status(self, text: str) -> None:
        """What the run is doing now, at the end of the bar."""
        self.bar.set_postfix_str(text, refresh=True)

    def update(self, n: int = 1) -> None:
        self.bar.update(n)

    def write(self, text: str, file: TextIO | None = None) -> None:
        """A line above the bar (``file`` default: stdout)."""
        from tqdm import tqdm

        file = file or sys.stdout
        if not self.enabled:
            print(text, file=file, flush=True)
            return
        # stdout and the bar's stderr share the screen: the bar goes while the line is written
        with tqdm.external_write_mode(file=self._tty):
            print(text, file=file, flush=True)

    def close(self) -> None:
        """Give file descriptor 2 back, write the lines still in the pipe above the bar, end the bar."""
        if self._saved_fd is not None:
            sys.stderr.flush()
            os.dup2(self._saved_fd, 2)      # closes the pipe's write end: the reader sees its end
            os.close(self._saved_fd)
            self._saved_fd = None
            if self._reader is not None:
                self._reader.join(5.0)
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        if self._tty is not None:
            self._tty.close()
            self._tty = None

    def __exit__(self, *exc) -> None:
        self.close()


def visible_lines(text: str) -> list[str]:
    """The lines a terminal shows for ``text``: ``\\r`` returns to column 0 and what follows
    overwrites; trailing blanks dropped. For checking what a user sees from captured output."""
    out = []
    for raw in text.split('\n'):
        line: list[str] = []
        col = 0
        for ch in raw:
            if ch == '\r':
                col = 0
                continue
            if col < len(line):
                line[col] = ch
            else:
                line.append(ch)
            col += 1
        out.append(''.join(line).rstrip())
    return out

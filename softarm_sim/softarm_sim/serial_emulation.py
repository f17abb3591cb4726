"""Serve an emulated serial device over a pseudo-terminal or a TCP socket, at wire speed.

A pty or a socket moves bytes at host speed; a UART at ``baud`` moves one byte per 10 bit times
(start bit, 8 data bits, stop bit). :class:`PacedSerialServer` restores that: every received byte
gets the wire time ``t_rx = max(t_rx_prev, t_arrival) + 10/baud`` at which the device acts on it,
and every reply is written when its last byte would be off the wire,
``t_tx = max(t_tx_prev, t_rx) + len(reply) · 10/baud`` (RX and TX are separate wires, as on a
UART). So a driver talking to the emulator sees the latency and the throughput of the real line,
and a benchmark can be measured against the wire-speed bound. (A command takes effect when the
device would have received it; the device's state is computed at that wire time.)

Endpoints: ``pty`` (``os.openpty``; the slave path, or a stable symlink to it, is the port a
driver opens with pyserial) or ``tcp`` (pyserial URL ``socket://host:port``, one client at a time).
The server can be stopped and started again on the same link/port: that is how tests unplug and
replug the device.

The serving thread sleeps in ``select`` until a byte arrives or a reply is due (a pipe wakes it
to stop): an idle emulator costs no CPU and never competes for the GIL with the driver it serves
in the same process. The devices advance their own dynamics to the wire time of each byte, in
steps of at most ``MAX_STEP`` (see the device models), so they need no clock tick.
"""
from __future__ import annotations

import os
import select
import signal
import socket
import threading
import time
import tty
from collections import deque
from pathlib import Path
from typing import Protocol


class EmulatedDevice(Protocol):
    """What the server drives: a byte sink that answers."""

    def receive(self, byte: int, t: float) -> bytes:
        """One byte arrived (wire time ``t``, s, monotonic); return the bytes to send back."""


class PacedSerialServer:
    """Run ``device`` behind a pty or TCP endpoint on a thread, pacing bytes at ``baud``.

    :param device: the emulated device (or bus of devices).
    :param baud: emulated baud rate, bit/s; ``0`` = no pacing (host speed).
    :param mode: ``'pty'`` or ``'tcp'``.
    :param link: for ``pty``: a path to make a symlink to the slave (stable across restarts).
    :param host: for ``tcp``: address to listen on.
    :param port: for ``tcp``: port, ``0`` picks a free one (see :attr:`url`).
    """

    def __init__(self, device: EmulatedDevice, baud: int = 115200, mode: str = 'pty',
                 link: str | os.PathLike | None = None, host: str = '127.0.0.1', port: int = 0) -> None:
        if mode not in ('pty', 'tcp'):
            raise ValueError(f"mode must be 'pty' or 'tcp', got {mode!r}")
        self.device = device
        self.byte_time = 10.0 / baud if baud else 0.0
        self.mode = mode
        self.link = Path(link) if link else None
        self.host, self.port = host, port
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake: tuple[int, int] | None = None   # (read, write) ends of the stop pipe
        self._master: int | None = None
        self._slave: int | None = None
        self._listen: socket.socket | None = None
        self.slave_path: str | None = None
        self.bytes_rx = 0
        self.bytes_tx = 0
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        """The pyserial port (path or URL) a driver opens."""
        if self.mode == 'tcp':
            return f'socket://{self.host}:{self.port}'
        return str(self.link) if self.link else str(self.slave_path)

    def start(self) -> 'PacedSerialServer':
        """Open the endpoint and start serving; returns ``self``."""
        if self._thread is not None:
            return self
        self._stop.clear()
        self._wake = os.pipe()
        if self.mode == 'pty':
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave)
            self.slave_path = os.ttyname(self._slave)
            if self.link:
                tmp = self.link.with_name(self.link.name + '.tmp')
                tmp.unlink(missing_ok=True)
                tmp.symlink_to(self.slave_path)
                os.replace(tmp, self.link)
        else:
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((self.host, self.port))
            s.listen(1)
            self.port = s.getsockname()[1]
            self._listen = s
        self._thread = threading.Thread(target=self._run, name='serial-emulation', daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving and close the endpoint (the device "disappears")."""
        self._stop.set()
        if self._wake is not None:
            os.write(self._wake[1], b'x')
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        for fd in (self._master, self._slave, *(self._wake or ())):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = self._wake = None
        if self._listen is not None:
            self._listen.close()
            self._listen = None
        if self.link is not None:
            try:
                if self.link.is_symlink():
                    self.link.unlink()
            except OSError:
                pass

    def __enter__(self) -> 'PacedSerialServer':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- the serving loop -------------------------------------------------------------------
    def _run(self) -> None:
        if self.mode == 'pty':
            self._serve(self._master, lambda fd, n: os.read(fd, n), lambda fd, b: os.write(fd, b))
            return
        while not self._stop.is_set():
            r, _, _ = select.select([self._listen, self._wake[0]], [], [])
            if self._wake[0] in r:
                return
            try:
                conn, _ = self._listen.accept()
            except OSError:
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                self._serve(conn.fileno(), lambda fd, n: conn.recv(n), lambda fd, b: conn.send(b))
            finally:
                conn.close()

    def _serve(self, fd: int, read, write) -> None:
        # Bytes are parsed when they reach the endpoint and stamped with their wire time
        # t_rx = max(t_rx_prev, t_arrival) + 10/baud; the device acts at that (slightly future)
        # time and each reply is written in one piece when its last byte would have left the
        # device's TX line: t_tx = max(t_tx_prev, t_rx) + len(reply) * 10/baud. What the driver
        # observes -- when every answer arrives, how many bytes per second the line carries -- is
        # the wire's or later (replies to one burst are written together when the last of them is
        # complete: never earlier than the wire would deliver them); the loop wakes once per
        # burst, not once per byte, and otherwise sleeps until a reply is due or a byte comes.
        tx: deque[tuple[float, bytes]] = deque()    # (wire time the reply is complete, bytes)
        t_rx = t_tx = 0.0
        bt = self.byte_time
        wake = self._wake[0]
        while not self._stop.is_set():
            timeout = max(0.0, tx[0][0] - time.monotonic()) if tx else None
            try:
                r, _, _ = select.select([fd, wake], [], [], timeout)
            except (OSError, ValueError):
                return
            if wake in r:
                return
            now = time.monotonic()
            if fd in r:
                try:
                    data = read(fd, 4096)
                except OSError:   # pty: the slave side is not open (EIO); keep serving
                    data = None
                    time.sleep(0.002)
                if data == b'':  # tcp peer closed
                    return
                if data:
                    self.bytes_rx += len(data)
                    for b in data:
                        t_rx = max(t_rx, now) + bt
                        out = self.device.receive(b, t_rx)
                        if out:
                            t_tx = max(t_tx, t_rx) + len(out) * bt
                            if tx:   # replies to one burst go out together, when the last is done
                                tx[-1] = (t_tx, tx[-1][1] + out)
                            else:
                                tx.append((t_tx, out))
            now = time.monotonic()
            send = bytearray()
            while tx and tx[0][0] <= now:
                send += tx.popleft()[1]
            if send:
                try:
                    write(fd, bytes(send))
                    self.bytes_tx += len(send)
                except OSError:
                    return


class ServedEmulator:
    """An emulated bus (``self.bus``) behind its :class:`PacedSerialServer` (``self.server``):
    the lifecycle the Jrk and Tic emulators share. ``with emulator:`` starts and stops it."""

    server: PacedSerialServer

    @property
    def url(self) -> str:
        """The pyserial URL the driver opens (a pty path or ``socket://host:port``)."""
        return self.server.url

    def start(self):
        self.server.start()
        return self

    def stop(self) -> None:
        self.server.stop()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def serve(self, banner: str) -> int:
        """Serve until SIGINT or SIGTERM (an executable's ``main``); print ``banner`` (``{url}``
        filled in) once serving, as the line a parent process waits for. Returns 0."""
        done = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: done.set())
        self.start()
        print(banner.format(url=self.url), flush=True)
        try:
            while not done.wait(0.2):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
        return 0

"""A serial line for tests: a pseudo-terminal whose other end is relayed to a TCP port."""

from __future__ import annotations

import os
import pty
import socket
import threading
import tty


class PtyRelay:
    """A serial line: a pseudo-terminal (raw mode) whose master end two threads relay, byte
    for byte, to and from a TCP port on 127.0.0.1. `device` is the terminal to open."""

    def __init__(self, port: int) -> None:
        self.master, self.terminal = pty.openpty()
        tty.setraw(self.terminal)  # no echo, no line editing before the link opens it
        self.device = os.ttyname(self.terminal)
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.relayed = {"to-vehicle": 0, "to-agent": 0}  # bytes
        self.threads = [
            threading.Thread(target=self._to_vehicle, daemon=True),
            threading.Thread(target=self._to_agent, daemon=True),
        ]
        for thread in self.threads:
            thread.start()

    def _to_vehicle(self) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:  # EIO: every terminal end is closed
                return
            if not data:
                return
            self.sock.sendall(data)
            self.relayed["to-vehicle"] += len(data)

    def _to_agent(self) -> None:
        while True:
            try:
                data = self.sock.recv(4096)
                if not data:
                    return
                os.write(self.master, data)
            except OSError:  # the vehicle's end reset, or every terminal end closed
                return
            self.relayed["to-agent"] += len(data)

    def close(self) -> None:
        """Stop both threads (after the link closed its end of the terminal)."""
        os.close(self.terminal)  # the master's reader then gets EIO
        self.sock.shutdown(socket.SHUT_RDWR)  # the socket's reader then gets b""
        for thread in self.threads:
            thread.join(5.0)
        self.sock.close()
        os.close(self.master)

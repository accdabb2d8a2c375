"""A serial device for either process: non-blocking bytes in and out, lost and reopened without a traceback.

A USB adapter pulled out, a flight controller rebooting (its USB device goes away and comes back
under the same ``/dev/serial/by-id/...`` name), or the other end of a pseudo-terminal closing all
show up the same way: a read or write error, or a readable device that gives no data. The port then
closes, reports the loss once (:attr:`SerialPort.events`), and tries to open the same path again
every :data:`REOPEN_EVERY_S` until it succeeds; "back" is reported when the device delivers data
again. What a process does about a loss is its own business, not this module's: the companion
releases, waits and configures afresh (``companion.link``), the plant flies on and says so
(``plantsim.link.SerialLink``).

The one reopen policy of the project, so it is here, the one module of ``protocol`` that touches a
device: the two processes never import each other. It reads no clock of its own (the reopen
schedule runs on the ``clock`` it is given) and each process's ``link`` module owns the port it
opens. pymavlink's ``mavserial`` is not used because it opens the device once and reports a
vanished one by raising from inside its reads.
"""

from __future__ import annotations

import os
import select
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
from typing import Any

from protocol.connection import Connection

__all__ = ["SerialPort", "PortEvent", "PortEventKind", "REOPEN_EVERY_S", "TX_QUEUE_BYTES"]

REOPEN_EVERY_S = 0.5
TX_QUEUE_BYTES = 4096  # about 45 overrides; a frame that does not fit is dropped whole and counted


class PortEventKind(str, Enum):
    WAITING = "waiting"  # the device was not there at start (not enumerated yet): opened when it appears
    LOST = "lost"
    BACK = "back"


@dataclass(frozen=True)
class PortEvent:
    """The device is not there yet (``waiting``), went away (``lost``) or delivered data again
    (``back``), with why, in words."""

    kind: PortEventKind
    text: str


class SerialPort:
    """One serial device by path (any path: a udev symlink, a pty), 8N1, no flow control.

    Parameters
    ----------
    endpoint
        The parsed connection (device path and baud rate).
    clock
        Monotonic clock [s] for the reopen schedule.
    flow_control
        RTS/CTS hardware flow control (for a flight controller port with BRD_SERn_RTSCTS = 1).
    tx_queue_bytes
        Bound of the transmit queue [bytes]: a write that does not fit is dropped whole and counted.
    read_size, max_reads
        Bytes asked of one read, and reads taken per :meth:`read` at the most.

    Raises
    ------
    OSError
        When the device is there at start but cannot be opened (``serial.SerialException`` is an
        OSError). A device path that does not exist yet is waited for: reported once as
        ``waiting`` and opened as soon as it appears, as after a loss.
    """

    def __init__(
        self, endpoint: Connection, *, clock: Callable[[], float] = time.monotonic, flow_control: bool = False,
        tx_queue_bytes: int = TX_QUEUE_BYTES, read_size: int = 4096, max_reads: int = 64,
    ) -> None:
        self.endpoint = endpoint
        self.flow_control = flow_control
        self.events: list[PortEvent] = []
        self.losses = 0
        self.tx_dropped = 0
        self.reopened = False  # set when the device opened again after a loss (the owner clears it)
        self._tx_queue_bytes = tx_queue_bytes
        self._read_size = read_size
        self._max_reads = max_reads
        self._clock = clock
        self._port: Any = None  # a serial.Serial while open (pyserial has no type information)
        self._fd: int | None = None
        self._tx = bytearray()
        self._next_try = 0.0
        self._down = False
        self._pending_data = b""  # bytes read while checking for a hang-up
        try:
            self._open()
        except (OSError, ValueError):
            if os.path.exists(endpoint.device):
                raise  # there, but it cannot be opened (permissions, not a tty): a person must look
            # not there yet: at boot the flight controller's USB device often enumerates after the
            # companion starts; wait for it as for a device lost (--connect-timeout bounds the wait)
            self._down = True
            self._next_try = self._clock() + REOPEN_EVERY_S
            self.events.append(PortEvent(
                PortEventKind.WAITING,
                f"serial device {endpoint.device} is not there (yet); trying to open it every {REOPEN_EVERY_S:g} s",
            ))

    @property
    def connected(self) -> bool:
        return self._fd is not None

    def fileno(self) -> int | None:
        return self._fd

    def _open(self) -> None:
        import serial  # pyserial, imported here so that network-only runs do not load it

        port = serial.Serial(
            self.endpoint.device, self.endpoint.baud, timeout=0, write_timeout=0,
            rtscts=self.flow_control, dsrdtr=False, xonxoff=False,
        )
        self._port = port
        self._fd = port.fileno()
        os.set_blocking(self._fd, False)

    def _lost(self, why: str) -> None:
        self.close()
        self._tx.clear()
        if not self._down:
            self._down = True
            self.losses += 1
            self.events.append(PortEvent(
                PortEventKind.LOST,
                f"serial device {self.endpoint.device} lost ({why}); trying to reopen it every {REOPEN_EVERY_S:g} s",
            ))
        self._next_try = self._clock() + REOPEN_EVERY_S

    def _try_reopen(self) -> None:
        now = self._clock()
        if now < self._next_try:
            return
        self._next_try = now + REOPEN_EVERY_S
        try:
            self._open()
        except (OSError, ValueError):
            return  # not back yet (serial.SerialException is an OSError)
        # "back" is said when the device delivers data (a path that opens but hangs up at once,
        # like a pty whose other end is gone, is still lost)
        self.reopened = True

    def wait_readable(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` [s] for input; while the device is lost, wait for the next reopen try."""
        if self._fd is None:
            delay = max(0.0, min(timeout_s, self._next_try - self._clock()))
            if delay > 0.0:
                time.sleep(delay)
            self._try_reopen()
            return self._fd is not None
        try:
            r, _, _ = select.select([self._fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError) as exc:
            self._lost(str(exc))
            return False
        return bool(r)

    def read(self) -> list[bytes]:
        """The chunks readable now (maybe none); a vanished device is noticed here."""
        out: list[bytes] = []
        if self._fd is None:
            self._try_reopen()
            if self._fd is None:
                return out
        for i in range(self._max_reads):
            try:
                data = os.read(self._fd, self._read_size)
            except BlockingIOError:
                break
            except OSError as exc:
                self._lost(exc.strerror or str(exc))
                break
            if not data:
                if i == 0 and self._hung_up():
                    self._lost("readable but no data: unplugged, or the other end closed")
                break
            if self._down:
                self._down = False
                self.events.append(PortEvent(PortEventKind.BACK, f"serial device {self.endpoint.device} is back"))
            out.append(data)
        if self._pending_data:  # read while checking for a hang-up: it was a live device after all
            out.append(self._pending_data)
            self._pending_data = b""
        self.flush()
        return out

    def _hung_up(self, tries: int = 3) -> bool:
        """Readable and empty ``tries`` times in a row: a hang-up, not a spurious wake-up.

        pyserial opens the port with VMIN = VTIME = 0, so a read with no data also returns nothing;
        a device that is gone stays readable and empty, a live one soon delivers or stops being readable.
        """
        fd = self._fd
        assert fd is not None  # asked only of an open port
        for _ in range(tries):
            try:
                r, _, _ = select.select([fd], [], [], 0.001)
            except (OSError, ValueError):
                return True
            if not r:
                return False
            try:
                data = os.read(fd, self._read_size)
            except BlockingIOError:
                return False
            except OSError:
                return True
            if data:
                self._pending_data = data
                return False
        return True

    def write(self, buf: bytes) -> bool:
        """Queue ``buf`` and write what the line takes now; False if it was dropped (lost, or queue full)."""
        if self._fd is None:
            return False
        if len(self._tx) + len(buf) > self._tx_queue_bytes:
            self.tx_dropped += 1
            return False
        self._tx += buf
        self.flush()
        return True

    def flush(self) -> None:
        if self._fd is None or not self._tx:
            return
        try:
            n = os.write(self._fd, self._tx)
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(exc.strerror or str(exc))
            return
        del self._tx[:n]

    def close(self) -> None:
        """Close the device now (its owner reads and waits on it no more)."""
        if self._port is not None:
            try:
                self._port.close()
            except (OSError, ValueError):
                pass
        self._port = None
        self._fd = None

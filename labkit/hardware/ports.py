"""Finding the motor board among the computer's serial ports.

A port is taken to be an Arduino Uno (or a clone) only if its USB vendor and
product ids match :data:`KNOWN_BOARDS` -- never by a catch-all match on the
description, the mistake TCLab users reported (it picked unrelated USB-serial
adapters). An explicit ``port=`` always wins.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

from labkit.errors import DeviceError

#: USB (vendor id, product id) of boards that can run ``firmware/labkit_motor``.
#: Sources: Arduino's ``boards.txt`` (``uno.vid/pid``), the Linux usb.ids list.
KNOWN_BOARDS: dict[tuple[int, int], str] = {
    (0x2341, 0x0043): "Arduino Uno R3 (ATmega16U2 USB)",
    (0x2341, 0x0001): "Arduino Uno (ATmega8U2 USB)",
    (0x2341, 0x0243): "Genuino Uno (ATmega16U2 USB)",
    (0x2A03, 0x0043): "Arduino Uno (arduino.org, ATmega16U2 USB)",
    (0x1A86, 0x7523): "Uno clone with a CH340 USB-serial chip",
    (0x0403, 0x6001): "Arduino/clone with an FTDI FT232R USB-serial chip",
}

@dataclass(frozen=True)
class PortInfo:
    """One serial port: ``device`` path, USB ``vid``/``pid`` (or None), ``description``, matched ``board``."""

    device: str
    vid: int | None
    pid: int | None
    description: str
    serial_number: str | None
    board: str | None

    @property
    def usb_id(self) -> str:
        if self.vid is None or self.pid is None:
            return "----:----"
        return f"{self.vid:04x}:{self.pid:04x}"

    def line(self) -> str:
        mark = f"  <- {self.board}" if self.board else ""
        return f"{self.device}  {self.usb_id}  {self.description}{mark}"


def _default_comports() -> Iterable:
    from serial.tools import list_ports

    return list_ports.comports()


def list_ports(comports: Callable[[], Iterable] | None = None) -> list[PortInfo]:
    """All serial ports, each marked with the board it looks like (from its USB vid/pid).

    Parameters
    ----------
    comports : callable, optional
        Returns pyserial ``ListPortInfo``-like objects (``device``, ``vid``,
        ``pid``, ``description``, ``serial_number``); default
        :func:`serial.tools.list_ports.comports`. Tests inject their own.
    """
    found = []
    for p in (comports or _default_comports)():
        vid, pid = getattr(p, "vid", None), getattr(p, "pid", None)
        board = KNOWN_BOARDS.get((vid, pid)) if vid is not None and pid is not None else None
        desc = getattr(p, "description", None) or "n/a"
        found.append(PortInfo(str(p.device), vid, pid, str(desc), getattr(p, "serial_number", None), board))
    return sorted(found, key=lambda q: (q.board is None, q.device))


def _listing(ports: list[PortInfo]) -> str:
    if not ports:
        return "no serial ports at all"
    return "; ".join(p.line() for p in ports)


def find_board(port: str | None = "auto", *, comports: Callable[[], Iterable] | None = None) -> str:
    """The serial device of the motor board.

    Parameters
    ----------
    port : str or None
        A device path (``"/dev/ttyACM0"``, ``"COM3"``, a pty, a pyserial URL such
        as ``"loop://"``) is returned unchanged. ``"auto"`` or ``None``: the one
        port whose USB vid/pid is in :data:`KNOWN_BOARDS`.

    Raises
    ------
    DeviceError
        No board, or several: the message lists every port found and says how to
        pick one.
    """
    if port is not None and port.strip().lower() != "auto":
        if not port.strip():
            raise DeviceError("port is empty; pass 'auto', 'sim' or a device such as '/dev/ttyACM0'.")
        return port
    ports = list_ports(comports)
    boards = [p for p in ports if p.board]
    if len(boards) == 1:
        return boards[0].device
    if not boards:
        raise DeviceError(
            "no Arduino motor board found by USB id (looked for "
            + ", ".join(f"{v:04x}:{p:04x}" for v, p in KNOWN_BOARDS)
            + f"); ports found: {_listing(ports)}. Plug the board in (USB) and try again, "
            "pass the port explicitly (port='/dev/ttyACM0' or --port), or use 'sim' for the simulator."
        )
    raise DeviceError(
        f"{len(boards)} boards found: {_listing(boards)}. Say which one to use with "
        f"port={boards[0].device!r} (or --port {boards[0].device})."
    )

"""``labkit ports``: list the serial ports and mark the ones that look like the motor board."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "ports",
        help="list serial ports; boards are recognised by USB vendor/product id",
        description="List the serial ports. A port whose USB vid:pid is an Arduino Uno or a common clone "
                    "(CH340, FTDI) is marked; `--port auto` picks it when it is the only one.",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.hardware.ports import KNOWN_BOARDS, list_ports

    ports = list_ports()
    if not ports:
        print("no serial ports found. Plug the board in (USB), or use --port sim for the simulator "
              "(`labkit hil` starts a simulated Arduino running the real firmware).")
        return 0
    width = max(len(p.device) for p in ports)
    for p in ports:
        mark = f"  <- {p.board}" if p.board else ""
        print(f"{p.device:<{width}}  {p.usb_id}  {p.description}{mark}")
    n = sum(1 for p in ports if p.board)
    if n == 0:
        known = ", ".join(f"{v:04x}:{q:04x}" for v, q in KNOWN_BOARDS)
        print(f"no motor board among them (known USB ids: {known}); pass --port DEVICE to use one anyway.")
    elif n > 1:
        print(f"{n} boards found: pass --port DEVICE to choose one.")
    return 0

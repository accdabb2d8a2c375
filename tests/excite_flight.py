"""An excitation flight end to end: ``companion --excite`` (real process, recording MCAP) flies plantsim
(real process) over loopback UDP in lockstep; the recording is what ``tools identify`` reads."""

from __future__ import annotations

import time

from conftest import free_udp_port
from procs import companion, plant


def excite_flight(path: str, excite: str, amplitude_deg: float, seconds: float, *plant_args: str,
                  companion_args: tuple[str, ...] = ()) -> list[str]:
    """Fly ``excite`` for ``seconds`` after engaging; return the companion's stderr lines."""
    port = free_udp_port()
    comp = companion(port, "--clock", "lockstep", "--excite", excite, "--amplitude", f"{amplitude_deg:g}",
                     "--duration", f"{seconds + 1.0:g}", "--record", path, "--connect-timeout", "60",
                     *companion_args)
    pl = None
    try:
        comp.wait_line("companion: excitation")
        time.sleep(0.3)  # the listener must be up before the plant's first datagram matters
        pl = plant(port, "--clock", "lockstep", "--quiet", *plant_args)
        rc = comp.wait(120)
        assert rc == 0, "\n".join(comp.lines)
    finally:
        comp.stop()
        if pl is not None:
            pl.stop()
    return comp.lines

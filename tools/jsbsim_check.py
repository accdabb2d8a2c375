"""``python -m tools jsbsim``: the JSBSim aircraft's trim and the plant's pitch/power hold, measured.

For each aircraft (``plantsim --model jsbsim:NAME``): the trim JSBSim found, 60 s at the trim stick
(roll, height and speed excursions, speed against real time), and 60 s of a 20 deg bank held by a
plain proportional roll loop (the plant's hold keeps height and speed without touching the aileron).
"""

from __future__ import annotations

import math
import sys
import time

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    from plantsim.dynamics import SimulationConfig
    from plantsim.jsbsim_plant import AIRCRAFT, JsbsimPlant, jsbsim_available
    from plantsim.models import JsbsimAircraft

    if argv:
        print("usage: python -m tools jsbsim (no options)", file=sys.stderr)
        return 2
    if not jsbsim_available():
        print("jsbsim: the jsbsim package is not installed (pip install 'rollpilot[jsbsim]')", file=sys.stderr)
        return 2
    for name in AIRCRAFT:
        t0 = time.perf_counter()
        p = JsbsimPlant(SimulationConfig(model=JsbsimAircraft(name)), seed=0)  # what make_plant builds
        t_load = time.perf_counter() - t0
        t0 = time.perf_counter()
        obs = [p.step(0.0, 0.0, 0.02) for _ in range(3000)]
        wall = time.perf_counter() - t0
        s, tr = p.setup, p.trim
        print(f"{name}: trimmed at {s.speed_kcas:g} KCAS, {s.height_ft:g} ft (load and trim {t_load:.2f} s): aileron "
              f"{tr['fcs/aileron-cmd-norm']:+.4f}, elevator {tr['fcs/elevator-cmd-norm']:+.4f}, throttle "
              f"{tr['fcs/throttle-cmd-norm']:.3f}, pitch {math.degrees(tr['attitude/theta-rad']):.2f} deg")
        print(f"  60 s at the trim stick: max |roll| {max(abs(math.degrees(o.roll_rad)) for o in obs):.3f} deg, height "
              f"{_span([o.height_ft - s.height_ft for o in obs], 1)} ft, speed "
              f"{_span([o.airspeed_kcas - s.speed_kcas for o in obs], 2)} kt; {60.0 / wall:.0f}x real time")
        p = JsbsimPlant(SimulationConfig(model=JsbsimAircraft(name)), seed=0)  # what make_plant builds
        o = p.observation
        obs = []
        for _ in range(3000):
            stick = math.radians(0.5 * (20.0 - math.degrees(o.roll_rad))) - 0.3 * o.rollspeed_rad_s
            o = p.step(stick, 0.0, 0.02)
            obs.append(o)
        print(f"  a 20 deg bank held 60 s by a P loop on roll: roll {math.degrees(obs[-1].roll_rad):.2f} deg at the end, "
              f"height {_span([o.height_ft - s.height_ft for o in obs], 1)} ft, speed "
              f"{_span([o.airspeed_kcas - s.speed_kcas for o in obs], 2)} kt, pitch {math.degrees(obs[-1].pitch_rad):.2f} deg")
    return 0


def _span(values: list[float], digits: int) -> str:
    return f"{min(values):+.{digits}f}..{max(values):+.{digits}f}"


if __name__ == "__main__":
    sys.exit(main())

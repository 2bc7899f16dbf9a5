"""Algorithm 1 in simulation: `python -m capsim.collect --out DIR [options]`, the command line of
one recording (`capsim.learning.recording`: the chosen locations of one person with one sensor
cover, in --workers processes, into one resumable dataset folder).

Bad input (unknown location, cover or person, --iterations 0, an --out holding another
configuration) prints one line on stderr and exits with status 2.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence

from capsim.cli import run_command
from capsim.learning.collection import SENSOR_CLEARANCE, CollectionError
from capsim.learning.recording import Args, collect

__all__ = ["main"]


PROG = "python -m capsim.collect"
DESCRIPTION = ("Algorithm 1 in simulation: at each limb location, move the sensor through targets drawn in S (p_y "
               "-10..10 cm, p_z 0..15 cm, theta_y and theta_z -pi/8..pi/8) at 3-10 cm/s and pi/20-pi/8 rad/s, "
               "recording Teensy counts and forward-kinematics labels at 100 Hz.")


def _run(args: Args) -> int:
    logging.getLogger("capsim.world.control").setLevel(logging.ERROR)  # safety stops: counted in the statistics
    try:
        summary = collect(args)
    except CollectionError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    except OSError as error:  # the disk filled up or went read-only during the collection
        print(f"{PROG}: error: cannot write into --out {args.out}: {error.strerror or error}", file=sys.stderr)
        return 2
    print(f"{summary['windows']} windows, {summary['robot_time_s'] / 60:.1f} min of robot time, "
          f"collected {summary['collected_iterations']} iterations in {summary['wall_time_s']:.0f} s")
    for name, stats in summary["locations"].items():
        tracking = stats["tracking"]["position_error_m"]
        print(f"  {name}: {stats['windows']} windows, tracking error {tracking['mean'] * 1000:.1f} mm mean "
              f"({tracking['max'] * 1000:.1f} max), {stats['clearance']['samples_below_limit']} samples under "
              f"{SENSOR_CLEARANCE * 1000:.0f} mm, {stats['force_stops']} force stops")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; returns the exit status."""
    try:
        return run_command(Args, _run, argv, prog=PROG, description=DESCRIPTION)
    except SystemExit as stop:  # --help, or a malformed flag (reported in one line)
        return int(stop.code or 0)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; run the same command again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

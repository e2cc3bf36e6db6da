"""The CNC controller emulator (docs/cnc.md): a part programme in a G-code subset, read
with gcodeparser, interpolated jerk-limited with ruckig, sent as CiA 402 setpoints over
CANopen (the stock ``canopen`` master on python-can) to the drives of
daemons/canopen/drives.h, at a fixed interpolation period with SYNC.

    gcode.py    the subset: parse, refuse with file, line and word
    limits.py   the machine's limits (TOML) and the drives' supervision settings
    plan.py     block-by-block jerk-limited interpolation, sampled at the period
    master.py   the CANopen master: boot, configure, enable, the cycle thread, faults
    run.py      one run: the order of things, trajectory.csv / timing.csv / cnc.json
    cli.py      ./grind cnc

``run(programme, bus_url, out_dir, ...)`` is what ``./grind cnc`` runs (and the
co-simulation front end can): it returns the summary written to cnc.json.
"""

from .errors import CncError, CncFault, ProgrammeError
from .master import EDS, Master, fault_reset
from .run import dry_run, run

__all__ = ["run", "dry_run", "fault_reset", "Master", "CncError", "CncFault",
           "ProgrammeError", "EDS"]

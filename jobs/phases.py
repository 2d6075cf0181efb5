"""Program step labels: the phase codes of :class:`jobs.Program` and the "no job" id."""

PHASES = ("idle", "approach", "layup", "retract", "transit")
IDLE, APPROACH, LAYUP, RETRACT, TRANSIT = range(5)
NO_JOB = -1

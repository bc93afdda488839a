"""The one statistics package: :mod:`~probe.stats.intervals` (CONFIDENCE, the Student t interval),
:mod:`~probe.stats.paired` (the seed-paired difference) and :mod:`~probe.stats.verdicts` (the
reading of an interval against 0 and the paper's effect). It imports nothing of probe but core."""

"""The campaign of a run: its measurement date, from the command line or the profile file."""

from __future__ import annotations

from datetime import date

from trackdeg.pipeline.results import MappedNetwork


def campaign_date(mapped: MappedNetwork, measured_on: date | None = None) -> date | None:
    """The run's measurement date: ``measured_on`` (``--measured-on``) or the profile's
    ``measured_on`` column; :class:`~trackdeg.errors.InputError` naming the file and column
    where both are given and differ."""
    from trackdeg.errors import InputError
    from trackdeg.io.problems import ProblemLog

    in_file = mapped.extras.measured_on if mapped.extras is not None else None
    if measured_on is not None and in_file is not None and measured_on != in_file:
        log = ProblemLog(mapped.input_files.get("profile", "profile"))
        log.add_error(None, "measured_on", f"the file says {in_file.isoformat()}, --measured-on "
                      f"{measured_on.isoformat()}: give one date (or none on the command line)")
        raise InputError.from_logs(log)
    return measured_on if measured_on is not None else in_file

"""Options several commands share: the detection settings (``sections``, ``run``, ``deploy``,
``serve``) and the campaign date (``run``, ``deploy``, ``serve``), turned into the one
:class:`trackdeg.network.detection.DetectionSettings` and a :class:`datetime.date`."""

from __future__ import annotations

from datetime import date
from typing import Annotated, Any

import typer

from trackdeg.cli.app import fail
from trackdeg.network.detection import DEFAULT_HALF_WINDOW, DEFAULT_MERGE_GAP, DEFAULT_THRESHOLD

ThresholdOpt = Annotated[float, typer.Option("--threshold", help="Degraded below this r = k / baseline [-].")]
WindowOpt = Annotated[int, typer.Option("--window", help="Half window W of the rolling-median baseline "
                                        "[sleepers].")]
MergeGapOpt = Annotated[int, typer.Option("--merge-gap", help="Merge hotspots at most this many sleepers "
                                          "apart [sleepers].")]
ModeOpt = Annotated[str, typer.Option("--mode", help="Section model: idealised | measured.")]
MeasuredOnOpt = Annotated[str | None, typer.Option("--measured-on", help="The campaign's measurement date, "
                                                   "YYYY-MM-DD (else the profile's measured_on column).",
                                                   show_default=False)]

__all__ = ["DEFAULT_HALF_WINDOW", "DEFAULT_MERGE_GAP", "DEFAULT_THRESHOLD", "MeasuredOnOpt", "MergeGapOpt",
           "ModeOpt", "ThresholdOpt", "WindowOpt", "detection_settings", "measured_date"]


def detection_settings(threshold: float, window: int, merge_gap: int, mode: str) -> Any:
    """The :class:`~trackdeg.network.detection.DetectionSettings` of the options; exit 2 naming
    the option that is out of range."""
    from trackdeg.errors import SectionError
    from trackdeg.network.detection import DetectionSettings

    try:
        return DetectionSettings(threshold=threshold, half_window=window, merge_gap=merge_gap, mode=mode)
    except SectionError as err:
        raise fail(f"{err} (options --threshold, --window, --merge-gap, --mode)") from None


def measured_date(value: str | None) -> date | None:
    """``--measured-on`` as a date; exit 2 unless it is a calendar date YYYY-MM-DD."""
    if value is None:
        return None
    try:
        if len(value) != 10:
            raise ValueError(value)
        return date.fromisoformat(value)
    except ValueError:
        raise fail(f"--measured-on {value!r}: not a calendar date YYYY-MM-DD") from None

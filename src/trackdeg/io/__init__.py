"""Where data enters and leaves: the packaged JSON schemas, the measurement-file readers, case
files, the problems found in input files, the settings that say where things go, and the
MCAP / Rerun recordings."""

"""logscan.samples."""

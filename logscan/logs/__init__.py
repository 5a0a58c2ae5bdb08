"""logscan.logs."""

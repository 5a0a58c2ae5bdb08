"""logscan.outputs."""

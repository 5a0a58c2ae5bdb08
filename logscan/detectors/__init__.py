"""logscan.detectors."""

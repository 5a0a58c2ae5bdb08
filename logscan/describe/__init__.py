"""logscan.describe."""

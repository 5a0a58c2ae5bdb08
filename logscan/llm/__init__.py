"""logscan.llm."""

"""``python -m logscan``: same as the ``logscan`` command."""

from logscan.cli import main

main()

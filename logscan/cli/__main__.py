"""``python -m logscan.cli``: same as the ``logscan`` command."""

from logscan.cli import main

main()
